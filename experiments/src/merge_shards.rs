//! `gapsim merge-shards`: the shards of a sharded `gapsim simulate` run (each folder with
//! its shard.json) joined into the files one run writes: scenarios.csv and summary.json
//! byte for byte as `gapsim simulate` writes them, and timing.json (the shards' wall times
//! summed).

use crate::run_output::{merge_shards, read_shard};
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim merge-shards`.
#[derive(Args)]
pub struct MergeShardsArgs {
    /// The shard folders (each written by `gapsim simulate --shard I/N --out DIR`), every
    /// shard of the run once, in any order.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    /// Write scenarios.csv, summary.json and timing.json here.
    #[arg(long)]
    out: PathBuf,
}

/// `gapsim merge-shards`.
pub fn merge(args: MergeShardsArgs) -> Result<ExitCode> {
    let shards = args
        .shards
        .iter()
        .map(|d| Ok((d.clone(), read_shard(d)?)))
        .collect::<Result<Vec<_>>>()?;
    let record = merge_shards(shards)?;
    let summary = record.summary()?;
    record.write(&args.out)?;
    println!(
        "{}: {} scenarios from {} shards, {} {:.2}; wrote {}/scenarios.csv, summary.json and timing.json",
        record.config.suite,
        record.rows.len(),
        args.shards.len(),
        record.score_kind,
        summary["final_score"].as_f64().unwrap_or(f64::NAN),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
