//! Ego4D VQ3D: formats, localization, metrics.
