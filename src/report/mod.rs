//! Exports: JSON / CSV / Markdown tables and SVG plots.
pub mod svg;
