//! `pofd plot DIR... --out curve.png`: learning curves from training directories
//! ([`pofd_lab::plot`]). Runs whose configs differ only in the seed are one curve: the mean
//! over seeds with a band from the lowest to the highest seed.

use std::path::PathBuf;

use pofd_lab::plot::{Plot, draw};

#[derive(clap::Args)]
pub struct PlotArgs {
    /// Training output directories (each with config.toml and metrics.jsonl).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// The PNG file to write.
    #[arg(long)]
    out: PathBuf,
    /// Plot the sparse return instead of the dense one.
    #[arg(long)]
    sparse: bool,
    /// The plot's title (default: "return" or "sparse return").
    #[arg(long)]
    title: Option<String>,
}

pub fn run(args: &PlotArgs) -> anyhow::Result<()> {
    Ok(draw(&Plot {
        dirs: args.dirs.clone(),
        png: args.out.clone(),
        sparse: args.sparse,
        title: args.title.clone(),
    })?)
}
