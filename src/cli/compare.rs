//! `vq3d-colmap compare`: arguments (not built yet).

#[derive(clap::Args, Debug)]
pub struct Args {}

pub async fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("`compare` is not built yet")
}
