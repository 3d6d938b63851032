//! Named sets of synth options (`--preset`). `hard` adds the segments on which COLMAP fails in
//! real Ego4D clips — fast head turns (blurred), glances at bare surfaces, a near-camera
//! occluder crossing the view, exposure jumps, plus motion blur and exposure jitter — and depth
//! maps with a monocular network's errors. Its rates were chosen by measurement so that COLMAP
//! 3.8 with the `egoloc` profile registers between 50% and 90% of a 300-frame clip
//! (docs/synth.md). Options given explicitly override the preset's.

use super::SynthOptions;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// The plain options (every default as documented).
    Default,
    /// Hard segments and predicted-depth errors.
    Hard,
}

impl Preset {
    /// Sets the preset's options on `o` (the caller then applies explicit options).
    pub fn apply(self, o: &mut SynthOptions) {
        match self {
            Preset::Default => {}
            Preset::Hard => {
                o.fast_turns = 2.0;
                o.bare_glances = 2.0;
                o.occluders = 2.0;
                o.exposure_jumps = 2.0;
                o.blur_fraction = 0.1;
                o.exposure_jitter = 0.08;
                o.depth_error = 1.0;
            }
        }
    }
}
