//! `vq3d-colmap demo`: arguments (not built yet).

#[derive(clap::Args, Debug)]
pub struct Args {}

pub async fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("`demo` is not built yet")
}
