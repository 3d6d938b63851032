//! `vq3d-colmap evaluate`: arguments (not built yet).

#[derive(clap::Args, Debug)]
pub struct Args {}

pub async fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("`evaluate` is not built yet")
}
