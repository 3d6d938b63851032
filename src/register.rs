//! TODO: register
