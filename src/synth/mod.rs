//! Synthetic egocentric clips with exact ground truth.
