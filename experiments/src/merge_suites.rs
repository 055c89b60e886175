//! `gapsim merge-suites`: the parts of a suite generated on several machines
//! (`gapsim generate --shard I/N`) joined into the file one `gapsim generate` writes, byte
//! for byte.

use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::scenario::{load_suite, save_suite, Suite};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim merge-suites`.
#[derive(Args)]
pub struct MergeSuitesArgs {
    /// The part files (NAME-seedS-nP.shard-I-of-N.bin as `gapsim generate --shard` names
    /// them), every part once, in any order.
    #[arg(required = true)]
    parts: Vec<PathBuf>,
    /// The suite file to write.
    #[arg(long)]
    out: PathBuf,
}

/// (I, N) of a part file's name.
fn part_of(path: &std::path::Path) -> Result<(usize, usize)> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let parse = || -> Option<(usize, usize)> {
        let tail = name.strip_suffix(".bin")?;
        let (_, spec) = tail.rsplit_once(".shard-")?;
        let (i, n) = spec.split_once("-of-")?;
        Some((i.parse().ok()?, n.parse().ok()?))
    };
    parse().with_context(|| {
        format!(
            "{}: not a part file name (NAME.shard-I-of-N.bin, as gapsim generate --shard writes)",
            path.display()
        )
    })
}

/// `gapsim merge-suites`.
pub fn merge(args: MergeSuitesArgs) -> Result<ExitCode> {
    let mut parts = args
        .parts
        .iter()
        .map(|p| Ok((part_of(p)?, p.clone())))
        .collect::<Result<Vec<_>>>()?;
    parts.sort();
    let shards = parts[0].0 .1;
    let have: Vec<(usize, usize)> = parts.iter().map(|p| p.0).collect();
    if have != (0..shards).map(|i| (i, shards)).collect::<Vec<_>>() {
        bail!("parts {have:?}: expected each of the {shards} parts exactly once");
    }
    let mut merged: Option<Suite> = None;
    for (_, path) in &parts {
        let part = load_suite(path)?;
        match &mut merged {
            None => merged = Some(part),
            Some(m) => {
                if (&m.name, m.seed, &m.generator_version)
                    != (&part.name, part.seed, &part.generator_version)
                {
                    bail!(
                        "{}: part of {} seed {} ({}), the first part is of {} seed {} ({})",
                        path.display(),
                        part.name,
                        part.seed,
                        part.generator_version,
                        m.name,
                        m.seed,
                        m.generator_version
                    );
                }
                m.scenarios.extend(part.scenarios);
            }
        }
    }
    let suite = merged.expect("at least one part");
    save_suite(&args.out, &suite)?;
    println!(
        "{}: {} scenarios of {} seed {} from {shards} parts",
        args.out.display(),
        suite.scenarios.len(),
        suite.name,
        suite.seed
    );
    Ok(ExitCode::SUCCESS)
}
