//! A campaign split across machines: `bench faults --shard K/N` runs every N-th case of the
//! whole matrix from the K-th, and `bench faults-merge` joins the shards' JSON into the report
//! one run gives. The split is by position in the matrix (classes in order, then seeds), so it
//! needs no coordination: any job array that numbers its jobs 1..N can run it.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::str::FromStr;

use anyhow::{Context, bail};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::{FaultClass, FaultsReport, analyse, render};

/// Largest number of shards (as many as cases a class may have).
pub const MAX_SHARDS: u64 = 100_000;

/// Largest shard report read, bytes (a report of 100 000 cases is about 60 MB).
const REPORT_LIMIT: u64 = 256 << 20;

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// Whether the case at `position` of the whole matrix (0-based) belongs to this shard.
    pub fn takes(self, position: usize) -> bool {
        position as u64 % self.count == self.index - 1
    }

    /// The position in the whole matrix of this shard's `k`-th case (0-based).
    fn position(self, k: usize) -> u64 {
        self.index - 1 + k as u64 * self.count
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || format!("{s:?} is not K/N with 1 <= K <= N <= {MAX_SHARDS}");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            k.trim().parse::<u64>().map_err(|_| bad())?,
            n.trim().parse::<u64>().map_err(|_| bad())?,
        );
        if index == 0 || index > count || count > MAX_SHARDS {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

/// Arguments of `bench faults-merge`.
#[derive(Debug, Clone, clap::Args)]
pub struct MergeArgs {
    /// The shards' JSON reports (`bench faults --shard K/N --json FILE`), one per shard, any order.
    #[arg(required = true)]
    pub reports: Vec<PathBuf>,
    /// Write the merged report here (the same schema as one run's `--json`).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Runs `bench faults-merge`: reads every shard, checks they are one campaign, prints the
/// table and writes the merged report.
pub fn run(args: MergeArgs) -> anyhow::Result<ExitCode> {
    merge_files(
        &args.reports,
        args.json.as_deref(),
        "bench faults",
        merge,
        |m| render::print_table(&m.cases, &m.classes),
    )
}

/// The shell of a `*-merge` command: `--json` proved writable first, every shard report read
/// (bounded, the failing file named, `what` the command that writes them), merged by `merge`
/// with this command line, printed by `print`, written to `--json`.
pub fn merge_files<T: Serialize + DeserializeOwned>(
    reports: &[PathBuf],
    json: Option<&Path>,
    what: &str,
    merge: impl FnOnce(Vec<(String, T)>, String) -> anyhow::Result<T>,
    print: impl FnOnce(&T),
) -> anyhow::Result<ExitCode> {
    if let Some(path) = json {
        plant::runtime::output::probe_file(path)
            .with_context(|| format!("--json {}", path.display()))?;
    }
    let mut shards = Vec::with_capacity(reports.len());
    for path in reports {
        let text = plant::input_file::read_to_string(path, REPORT_LIMIT)
            .with_context(|| format!("shard report {}", path.display()))?;
        let report: T = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a {what} report", path.display()))?;
        shards.push((path.display().to_string(), report));
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let merged = merge(shards, command)?;
    print(&merged);
    if let Some(path) = json {
        plant::runtime::timing::write_json(path, &merged).context("--json")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The report one unsharded run of the same campaign gives (its `command` aside): the cases
/// back in matrix order, the class rates recomputed. Refuses shards of different campaigns, a
/// shard given twice and a missing one, naming the file.
pub fn merge(shards: Vec<(String, FaultsReport)>, command: String) -> anyhow::Result<FaultsReport> {
    let Some((first_name, first)) = shards.first() else {
        bail!("no shard reports given");
    };
    let Some(count) = first.shard.map(|s| s.count.min(MAX_SHARDS)) else {
        bail!("{first_name} is not a shard (run with --shard K/N)");
    };
    let mut seen = vec![false; count as usize];
    let mut placed = Vec::new();
    for (name, report) in &shards {
        let Some(shard) = report.shard else {
            bail!("{name} is not a shard (run with --shard K/N)");
        };
        if shard.index == 0 || shard.index > shard.count || shard.count > MAX_SHARDS {
            bail!("{name} names shard {shard}, not K/N with 1 <= K <= N <= {MAX_SHARDS}");
        }
        if shard.count != count {
            bail!("{name} is shard {shard}, the others are of {count}");
        }
        if (report.clock, &report.preset, report.duration_s)
            != (first.clock, &first.preset, first.duration_s)
        {
            bail!(
                "{name} is another campaign (clock, preset or duration differ from {first_name})"
            );
        }
        if std::mem::replace(&mut seen[shard.index as usize - 1], true) {
            bail!("shard {shard} given twice ({name})");
        }
        for (k, case) in report.cases.iter().enumerate() {
            placed.push((shard.position(k), case.clone()));
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        bail!("shard {}/{count} is missing", missing + 1);
    }
    placed.sort_by_key(|(position, _)| *position);
    if placed.iter().enumerate().any(|(i, (p, _))| *p != i as u64) {
        bail!(
            "the shards' cases do not tile one campaign (a shard of another --cases or --classes?)"
        );
    }
    let cases: Vec<_> = placed.into_iter().map(|(_, case)| case).collect();
    let mut classes: Vec<FaultClass> = Vec::new();
    for case in &cases {
        if !classes.contains(&case.id.class) {
            classes.push(case.id.class);
        }
    }
    let rates = analyse::class_rates(&classes, &cases);
    Ok(FaultsReport {
        command,
        clock: first.clock,
        preset: first.preset.clone(),
        duration_s: first.duration_s,
        shard: None,
        cases,
        classes: rates,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_with_their_bounds() {
        assert_eq!("2/5".parse(), Ok(Shard { index: 2, count: 5 }));
        for bad in ["0/5", "6/5", "1/0", "5", "a/b", "1/100001", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_report_naming_an_impossible_shard_is_refused_not_a_panic() {
        let report = |index, count| FaultsReport {
            command: String::new(),
            clock: plant::runner::ClockMode::Lockstep,
            preset: "default".into(),
            duration_s: 25.0,
            shard: Some(Shard { index, count }),
            cases: vec![],
            classes: vec![],
        };
        for (index, count) in [(0, 2), (3, 2), (1, u64::MAX)] {
            let err = merge(vec![("a.json".into(), report(index, count))], String::new())
                .unwrap_err()
                .to_string();
            assert!(err.contains("a.json names shard"), "{err}");
        }
    }

    #[test]
    fn the_shards_tile_the_matrix_once() {
        let count = 3;
        let mut hits = [0u32; 10];
        for index in 1..=count {
            let shard = Shard { index, count };
            let mine: Vec<usize> = (0..10).filter(|&p| shard.takes(p)).collect();
            for (k, &p) in mine.iter().enumerate() {
                assert_eq!(shard.position(k), p as u64);
                hits[p] += 1;
            }
        }
        assert!(hits.iter().all(|&h| h == 1), "{hits:?}");
    }
}
