//! `tracksight study run|report`: the operator study of seed 7.4, headless.

use super::{bar, one_shot, progress_line, Fail};
use crate::config::study::{StudyCommand, StudyReportArgs, StudyRunArgs};
use crate::mission::{Condition, SEARCH_AND_RESCUE};
use crate::study::{self, paired, report, Trial};
use serde::Serialize;
use std::io::Write as _;
use std::sync::Arc;

pub fn name(command: &StudyCommand) -> &'static str {
    match command {
        StudyCommand::Run(_) => "tracksight study run",
        StudyCommand::Report(_) => "tracksight study report",
    }
}

pub fn run(command: &StudyCommand) -> Result<(), Fail> {
    match command {
        StudyCommand::Run(a) => run_cmd(a),
        StudyCommand::Report(a) => report_cmd(a),
    }
}

#[derive(Serialize)]
struct RunOut {
    condition: Condition,
    trials: Vec<Trial>,
    mean: report::Figures,
    std: report::Figures,
    all_found: usize,
    wall_s: f64,
}

fn run_cmd(a: &StudyRunArgs) -> Result<(), Fail> {
    one_shot(|| {
        let condition = Condition::parse(&a.condition).ok_or_else(|| {
            Fail::Usage(format!(
                "--condition {}: expected baseline, warn or assist",
                a.condition
            ))
        })?;
        if !(1..=1000).contains(&a.trials) {
            return Err(Fail::Usage(format!(
                "--trials {}: expected 1 to 1000",
                a.trials
            )));
        }
        if let Some(t) = a
            .time_limit
            .filter(|t| !(t.is_finite() && (1.0..=86_400.0).contains(t)))
        {
            return Err(Fail::Usage(format!(
                "--time-limit {t}: expected 1 to 86400 s"
            )));
        }
        if !(1..=256).contains(&a.ensemble) {
            return Err(Fail::Usage(format!(
                "--ensemble {}: expected 1 to 256",
                a.ensemble
            )));
        }
        let terrain = Arc::new(crate::config::load_terrain(&a.terrain).map_err(|e| e.to_string())?);
        let robot = Arc::new(crate::config::load_robot(&a.robot).map_err(|e| e.to_string())?);
        let mission = match a.mission.as_str() {
            SEARCH_AND_RESCUE => None,
            spec => Some(
                crate::config::load_mission(spec, &terrain, a.seed)
                    .map_err(|e| Fail::Usage(e.0))?,
            ),
        };
        let setup = study::Setup {
            terrain,
            robot,
            mission,
            ensemble: a.ensemble,
            time_limit_s: a.time_limit,
            profile: a.operator.profile(),
        };
        let threads = a
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let mut out_file = match &a.out {
            Some(p) => Some(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .map_err(|e| Fail::failed(format!("--out {}: {e}", p.display())))?,
            ),
            None => None,
        };
        let began = std::time::Instant::now();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let trials = study::run(&setup, condition, a.trials, a.seed, threads, &|_, t| {
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress_line(
                &format!(
                    "study {} {k}/{} trials; last: {} of {} found in {:.0} s, {} collisions, {} failures",
                    bar(k, a.trials),
                    a.trials,
                    t.found,
                    t.objects,
                    t.time_s,
                    t.collisions,
                    t.failures
                ),
                k == a.trials,
            );
        })
        .map_err(|e| Fail::failed(format!("{e:#}")))?;
        if let (Some(f), Some(p)) = (out_file.as_mut(), &a.out) {
            for t in &trials {
                let line = serde_json::to_string(t).map_err(|e| Fail::failed(e.to_string()))?;
                writeln!(f, "{line}")
                    .map_err(|e| Fail::failed(format!("--out {}: {e}", p.display())))?;
            }
        }
        let s = report::summarize(&trials, condition)
            .ok_or_else(|| Fail::failed("no trial ran".to_string()))?;
        Ok(RunOut {
            condition,
            all_found: s.all_found,
            mean: s.mean,
            std: s.std,
            trials,
            wall_s: began.elapsed().as_secs_f64(),
        })
    })
}

#[derive(Serialize)]
struct ReportOut {
    conditions: Vec<report::Summary>,
    /// Warn and assist against baseline, paired by mission and seed.
    paired: paired::Pairing,
    trials: usize,
}

fn report_cmd(a: &StudyReportArgs) -> Result<(), Fail> {
    one_shot(|| {
        let mut trials = Vec::new();
        for f in &a.files {
            let text = std::fs::read_to_string(f)
                .map_err(|e| Fail::Usage(format!("{}: {e}", f.display())))?;
            trials.extend(report::read(&f.display().to_string(), &text).map_err(Fail::Usage)?);
        }
        if trials.is_empty() {
            return Err(Fail::Usage("the files hold no trials".into()));
        }
        let summaries = report::summaries(&trials);
        let pairing = paired::pairing(&trials);
        eprint!("{}", report::table(&summaries));
        eprint!("{}", paired::table(&pairing));
        if let Some(p) = &a.svg {
            std::fs::write(p, paired::svg(&summaries, &pairing))
                .map_err(|e| Fail::failed(format!("--svg {}: {e}", p.display())))?;
        }
        Ok(ReportOut {
            trials: trials.len(),
            conditions: summaries,
            paired: pairing,
        })
    })
}
