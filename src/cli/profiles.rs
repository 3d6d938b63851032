//! `vq3d-colmap profiles`: the built-in COLMAP profiles with their one-line purpose, or one
//! profile's options.

use crate::colmap::profile::{BUILTIN, Profile};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Show this profile's options (a built-in name or a TOML path).
    pub name: Option<String>,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    match &args.name {
        Some(name) => {
            let p = Profile::load(name)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&p)?);
            } else {
                println!("{}: {}", p.name, p.description);
                println!("matcher: {:?}", p.matcher);
                println!("mapper: {}", p.mapper_type.name());
                for (stage, opts) in &p.stages {
                    println!("[{stage}]");
                    for (k, v) in opts {
                        println!("  --{k} {v}");
                    }
                }
            }
        }
        None => {
            let all: Vec<Profile> = BUILTIN.iter().map(|(n, t)| Profile::parse(n, t)).collect::<Result<_, _>>()?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&all)?);
            } else {
                let w = all.iter().map(|p| p.name.len()).max().unwrap_or(0);
                for p in &all {
                    println!("{:<w$}  {}", p.name, p.description);
                }
            }
        }
    }
    Ok(0)
}
