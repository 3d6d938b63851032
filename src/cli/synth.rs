//! `vq3d-colmap synth`: arguments (not built yet).

#[derive(clap::Args, Debug)]
pub struct Args {}

pub async fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("`synth` is not built yet")
}
