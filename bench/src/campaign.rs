//! `bench campaign`: the in-process Monte Carlo campaigns (plant simulator and controller in one
//! process, no bus) as a command, so a campaign of thousands of cases fans out over machines.
//!
//! ```text
//! bench campaign --kind rigs --cases 500 --seed 1 --json rigs.json           # one run
//! bench campaign --kind rigs --cases 500 --seed 1 --shard 3/8 --json s3.json # one job of eight
//! bench campaign-merge s*.json --json rigs.json                              # what one run gives
//! ```
//!
//! The cases are drawn from the seed whole and then split by position, as `bench faults
//! --shard` splits its matrix, so shard K of N runs the same rigs it would run in one go.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use controller::campaign::{self, Case, Outcome, RigRanges};
use plant::runtime::flags::within;
use serde::{Deserialize, Serialize};

use crate::faults_cmd::Shard;
use crate::faults_cmd::shard::MAX_SHARDS;

/// Which cases a campaign draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// Random rigs (parameters +-25 %, drive lag and gain, joint friction, encoders, positions
    /// only), the controller told nothing.
    Rigs,
    /// The same random rigs, the controller told their true values.
    RigsTold,
    /// Random mismatches of the ideal plant (+-20 % in m2, m3, l1, l2, delay, noise, kicks).
    Mismatch,
}

impl Kind {
    fn cases(self, n: usize, seed: u64) -> Vec<Case> {
        match self {
            Self::Rigs => campaign::rig_random_cases(n, seed, &RigRanges::RIG, false),
            Self::RigsTold => campaign::rig_random_cases(n, seed, &RigRanges::RIG, true),
            Self::Mismatch => campaign::random_cases(n, seed),
        }
    }
}

/// Which campaign: the flags that draw and run its cases, and the same keys in the report of
/// every shard of it.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args, Serialize, Deserialize)]
pub struct Campaign {
    /// Which cases.
    #[arg(long, value_enum, default_value_t = Kind::Rigs)]
    pub kind: Kind,
    /// Number of random cases of the whole campaign [1, 1000000].
    // A shard runs about `cases / N` of them; the report says whose total this is.
    #[arg(long, default_value_t = 500, value_parser = within(1usize, 1_000_000))]
    #[serde(rename = "cases_total")]
    pub cases: usize,
    /// Seed the cases are drawn from.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Controller preset (a name or a TOML file).
    #[arg(long, default_value = "default")]
    pub preset: String,
}

/// Arguments of `bench campaign`.
#[derive(Debug, Clone, clap::Args)]
pub struct CampaignArgs {
    #[command(flatten)]
    pub campaign: Campaign,
    /// Run only shard K of N: every N-th case from the K-th (1 <= K <= N <= 100000);
    /// `bench campaign-merge` joins the shards' `--json` reports.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
    /// Write every case and the summary as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print every case, not only the failures.
    #[arg(long)]
    pub verbose: bool,
}

/// One case's outcome, at its position among the whole campaign's cases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseResult {
    pub position: u64,
    /// The case's parameters, as one line.
    pub name: String,
    pub success: bool,
    /// Start of the first 5 s upright, s (absent: never).
    pub upright_time_s: Option<f64>,
    pub max_abs_x_m: f64,
    pub rail_touched: bool,
    pub transitions: usize,
    pub rail_guards: usize,
    /// Caught rods 2 lost again.
    pub lost_catches: usize,
    /// Time in stage 3, s.
    pub balance_s: f64,
    /// x, x', th1, th1', th2, th2' at the end (SI, angles from upright).
    pub final_state: [f64; 6],
}

/// The rates of a campaign's cases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    pub successes: usize,
    pub total: usize,
    pub rate: f64,
    /// Median and 90th percentile upright time of the successes, s.
    pub upright_p50_s: Option<f64>,
    pub upright_p90_s: Option<f64>,
    /// Median upright time over every case, a failure counting as never (absent then), s.
    pub upright_p50_all_s: Option<f64>,
    pub rail_touched: usize,
}

/// The JSON report of `bench campaign` (and of `bench campaign-merge`, with no shard).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignReport {
    pub command: String,
    /// As fields of this object: `kind`, `cases_total` (of the whole campaign), `seed`, `preset`.
    #[serde(flatten)]
    pub campaign: Campaign,
    pub shard: Option<Shard>,
    pub cases: Vec<CaseResult>,
    pub summary: CampaignSummary,
}

/// Runs `bench campaign`.
pub fn run(args: CampaignArgs) -> anyhow::Result<ExitCode> {
    if let Some(path) = &args.json {
        plant::runtime::output::probe_file(path)
            .with_context(|| format!("--json {}", path.display()))?;
    }
    let campaign = &args.campaign;
    let config = controller::Config::load(&campaign.preset)
        .with_context(|| format!("--preset {:?}", campaign.preset))?;
    let mut cases: Vec<(u64, Case)> = (0u64..)
        .zip(campaign.kind.cases(campaign.cases, campaign.seed))
        .collect();
    if let Some(shard) = args.shard {
        cases.retain(|(position, _)| shard.takes(*position as usize));
    }
    let only: Vec<Case> = cases.iter().map(|(_, c)| c.clone()).collect();
    let outcomes = campaign::run_cases(&config, &only)?;
    let results: Vec<CaseResult> = cases
        .iter()
        .zip(&outcomes)
        .map(|((position, case), out)| result(*position, case, out))
        .collect();
    let report = CampaignReport {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        campaign: campaign.clone(),
        shard: args.shard,
        summary: summarise(&results),
        cases: results,
    };
    print(&report, args.verbose);
    if let Some(path) = &args.json {
        plant::runtime::timing::write_json(path, &report).context("--json")?;
    }
    Ok(ExitCode::SUCCESS)
}

fn result(position: u64, case: &Case, out: &Outcome) -> CaseResult {
    CaseResult {
        position,
        name: case.name.clone(),
        success: out.success,
        upright_time_s: out.upright_time_s,
        max_abs_x_m: out.max_abs_x_m,
        rail_touched: out.rail_touched,
        transitions: out.transitions_total,
        rail_guards: out.rail_guards,
        lost_catches: out.lost_catches,
        balance_s: out.balance_s,
        final_state: out.final_state,
    }
}

/// The rates of `cases` (pure: the merge recomputes them from the shards' cases).
pub fn summarise(cases: &[CaseResult]) -> CampaignSummary {
    let mut times: Vec<f64> = cases
        .iter()
        .filter(|c| c.success)
        .filter_map(|c| c.upright_time_s)
        .collect();
    times.sort_by(f64::total_cmp);
    let mut all: Vec<f64> = cases
        .iter()
        .map(|c| match (c.success, c.upright_time_s) {
            (true, Some(t)) => t,
            _ => f64::INFINITY,
        })
        .collect();
    all.sort_by(f64::total_cmp);
    let successes = cases.iter().filter(|c| c.success).count();
    CampaignSummary {
        successes,
        total: cases.len(),
        rate: successes as f64 / cases.len().max(1) as f64,
        upright_p50_s: times.get(times.len() / 2).copied(),
        upright_p90_s: times.get(times.len() * 9 / 10).copied(),
        upright_p50_all_s: all.get(all.len() / 2).copied().filter(|t| t.is_finite()),
        rail_touched: cases.iter().filter(|c| c.rail_touched).count(),
    }
}

fn print(report: &CampaignReport, verbose: bool) {
    for c in report.cases.iter().filter(|c| verbose || !c.success) {
        println!(
            "  #{:<6} {:<5} upright {:>6} max|x| {:.3} rail {} guards {} lost {} {}",
            c.position,
            c.success,
            c.upright_time_s.map_or("-".into(), |t| format!("{t:.2}")),
            c.max_abs_x_m,
            c.rail_touched,
            c.rail_guards,
            c.lost_catches,
            c.name
        );
    }
    let s = &report.summary;
    let secs = |t: Option<f64>| t.map_or("-".into(), |t| format!("{t:.2} s"));
    println!(
        "{:?} seed {}{}: {}/{} ({:.1} %), upright p50 {} p90 {} of the successes, p50 {} of all \
         (a failure never), rail touched {}",
        report.campaign.kind,
        report.campaign.seed,
        report
            .shard
            .map_or(String::new(), |s| format!(" shard {s}")),
        s.successes,
        s.total,
        100.0 * s.rate,
        secs(s.upright_p50_s),
        secs(s.upright_p90_s),
        secs(s.upright_p50_all_s),
        s.rail_touched
    );
}

/// Arguments of `bench campaign-merge`.
#[derive(Debug, Clone, clap::Args)]
pub struct CampaignMergeArgs {
    /// The shards' JSON reports (`bench campaign --shard K/N --json FILE`), any order.
    #[arg(required = true)]
    pub reports: Vec<PathBuf>,
    /// Write the merged report here (the schema of one run's `--json`).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Runs `bench campaign-merge`.
pub fn merge_command(args: CampaignMergeArgs) -> anyhow::Result<ExitCode> {
    crate::faults_cmd::shard::merge_files(
        &args.reports,
        args.json.as_deref(),
        "bench campaign",
        merge,
        |m| print(m, false),
    )
}

/// The report one unsharded run gives (its `command` aside). Refuses shards of different
/// campaigns, a shard given twice or missing, and cases that do not tile the campaign.
pub fn merge(
    shards: Vec<(String, CampaignReport)>,
    command: String,
) -> anyhow::Result<CampaignReport> {
    let Some((first_name, first)) = shards.first() else {
        bail!("no shard reports given");
    };
    let Some(count) = first.shard.map(|s| s.count) else {
        bail!("{first_name} is not a shard (run with --shard K/N)");
    };
    if count == 0 || count > MAX_SHARDS {
        bail!("{first_name} names {count} shards, not 1 to {MAX_SHARDS}");
    }
    let mut seen = vec![false; count as usize];
    let mut cases = Vec::new();
    for (name, report) in &shards {
        let Some(shard) = report.shard else {
            bail!("{name} is not a shard (run with --shard K/N)");
        };
        if shard.index == 0 || shard.index > shard.count || shard.count != count {
            bail!("{name} is shard {shard}, not one of {count}");
        }
        if report.campaign != first.campaign {
            bail!(
                "{name} is another campaign (kind, cases, seed or preset differ from {first_name})"
            );
        }
        if std::mem::replace(&mut seen[shard.index as usize - 1], true) {
            bail!("shard {shard} given twice ({name})");
        }
        if report
            .cases
            .iter()
            .any(|c| !shard.takes(c.position as usize))
        {
            bail!("{name} holds a case that is not shard {shard}'s");
        }
        cases.extend(report.cases.iter().cloned());
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        bail!("shard {}/{count} is missing", missing + 1);
    }
    cases.sort_by_key(|c| c.position);
    if cases
        .iter()
        .enumerate()
        .any(|(i, c)| c.position != i as u64)
        || cases.len() != first.campaign.cases
    {
        bail!(
            "the shards' cases do not tile the campaign of {} cases",
            first.campaign.cases
        );
    }
    Ok(CampaignReport {
        command,
        campaign: first.campaign.clone(),
        shard: None,
        summary: summarise(&cases),
        cases,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case(position: u64, success: bool, t: Option<f64>) -> CaseResult {
        CaseResult {
            position,
            name: format!("case {position}"),
            success,
            upright_time_s: t,
            max_abs_x_m: 0.3,
            rail_touched: false,
            transitions: 3,
            rail_guards: 0,
            lost_catches: 0,
            balance_s: 10.0,
            final_state: [0.0; 6],
        }
    }

    fn report(shard: Option<Shard>, cases: Vec<CaseResult>) -> CampaignReport {
        CampaignReport {
            command: String::new(),
            campaign: Campaign {
                kind: Kind::Rigs,
                cases: 4,
                seed: 1,
                preset: "default".into(),
            },
            shard,
            summary: summarise(&cases),
            cases,
        }
    }

    #[test]
    fn the_summary_counts_a_failure_as_never_upright() {
        let s = summarise(&[
            case(0, true, Some(6.0)),
            case(1, false, Some(13.0)),
            case(2, true, Some(8.0)),
        ]);
        assert_eq!((s.successes, s.total), (2, 3));
        assert_eq!(s.upright_p50_s, Some(8.0));
        assert_eq!(s.upright_p50_all_s, Some(8.0));
        let none = summarise(&[case(0, false, None), case(1, false, None)]);
        assert_eq!(none.upright_p50_all_s, None);
    }

    #[test]
    fn merged_shards_are_the_whole_campaign_and_bad_sets_are_refused_by_name() {
        let all: Vec<_> = (0..4)
            .map(|p| case(p, p != 2, Some(6.0 + p as f64)))
            .collect();
        let shard = |index| Some(Shard { index, count: 2 });
        let part = |index: u64| {
            let cases = all
                .iter()
                .filter(|c| c.position % 2 == index - 1)
                .cloned()
                .collect();
            (format!("s{index}.json"), report(shard(index), cases))
        };
        let merged = merge(vec![part(2), part(1)], String::new()).unwrap();
        assert_eq!(merged, report(None, all.clone()));
        let err = |shards| merge(shards, String::new()).unwrap_err().to_string();
        assert!(err(vec![part(1)]).contains("shard 2/2 is missing"));
        assert!(err(vec![part(1), part(1)]).contains("given twice (s1.json)"));
        let mut other = part(2);
        other.1.campaign.seed = 9;
        assert!(err(vec![part(1), other]).contains("s2.json is another campaign"));
        let whole = ("w.json".to_string(), report(None, all));
        assert!(err(vec![whole]).contains("w.json is not a shard"));
    }
}
