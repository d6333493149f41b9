//! `tracksight calibrate` (fit a robot description to recorded drives) and `tracksight
//! simulate` (a scripted drive of the simulated robot, recorded to fit).

use super::{bar, one_shot, progress_line, Fail};
use crate::calibrate::{self, CalibrateParams, DriveData};
use crate::classify::data::parse_csv;
use crate::config::calibrate::{CalibrateArgs, SimulateArgs};
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// `FILE[@TERRAIN]`: a file that exists is a file, whatever it is called.
fn split_spec(spec: &str) -> (PathBuf, Option<&str>) {
    if Path::new(spec).exists() {
        return (PathBuf::from(spec), None);
    }
    match spec.rsplit_once('@') {
        Some((file, terrain)) if !terrain.is_empty() => (PathBuf::from(file), Some(terrain)),
        _ => (PathBuf::from(spec), None),
    }
}

/// Loads drives and their ground; the robot of the first recording that carries one.
struct Loader<'a> {
    default_terrain: Option<&'a str>,
    terrains: HashMap<String, Arc<Terrain>>,
    recorded_robot: Option<RobotDescription>,
}

impl Loader<'_> {
    fn terrain(&mut self, spec: &str) -> Result<Arc<Terrain>, Fail> {
        if let Some(t) = self.terrains.get(spec) {
            return Ok(t.clone());
        }
        let t = Arc::new(crate::config::load_terrain(spec).map_err(|e| e.to_string())?);
        self.terrains.insert(spec.to_string(), t.clone());
        Ok(t)
    }

    fn load(&mut self, spec: &str, check: bool) -> Result<DriveData, Fail> {
        let (path, terrain) = split_spec(spec);
        if !path.exists() {
            return Err(Fail::Usage(format!("{}: no such file", path.display())));
        }
        let is_mcap = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
        if is_mcap {
            let log = crate::replay::Log::read(&path).map_err(|e| e.to_string())?;
            let drive = log.drive(None)?;
            if self.recorded_robot.is_none() {
                let text = log.robot.to_string();
                self.recorded_robot =
                    RobotDescription::from_json(&text, &format!("{} (its robot)", log.source)).ok();
            }
            let terrain = match terrain.or(self.default_terrain) {
                Some(t) => self.terrain(t)?,
                None => Arc::new(log.terrain.clone()),
            };
            return Ok(DriveData {
                drive,
                terrain,
                check,
            });
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let drive = parse_csv(&text, &path).map_err(|e| e.to_string())?;
        let Some(t) = terrain.or(self.default_terrain) else {
            return Err(Fail::Usage(format!(
                "{}: a CSV drive does not say what ground it was driven on: add @TERRAIN \
                 (`{}@flat`) or --terrain T",
                path.display(),
                path.display()
            )));
        };
        Ok(DriveData {
            drive,
            terrain: self.terrain(t)?,
            check,
        })
    }
}

pub fn calibrate(a: &CalibrateArgs) -> Result<(), Fail> {
    one_shot(|| {
        if !(a.every.is_finite() && (0.1..=10.0).contains(&a.every)) {
            return Err(Fail::Usage(format!(
                "--every {}: expected 0.1 to 10 s",
                a.every
            )));
        }
        // Before minutes of fitting, not after.
        let parent = a.out.parent().filter(|p| !p.as_os_str().is_empty());
        if parent.is_some_and(|p| !p.is_dir()) {
            return Err(Fail::Usage(format!(
                "--out {}: no such folder to write the description into",
                a.out.display()
            )));
        }
        if a.max_evaluations == Some(0) {
            return Err(Fail::Usage("--max-evaluations must be at least 1".into()));
        }
        if !(a.min_material_s.is_finite() && a.min_material_s >= 0.0) {
            return Err(Fail::Usage(format!(
                "--min-material-s {}: expected a number of seconds >= 0",
                a.min_material_s
            )));
        }
        let mut loader = Loader {
            default_terrain: a.terrain.as_deref(),
            terrains: HashMap::new(),
            recorded_robot: None,
        };
        let mut drives = Vec::new();
        for spec in &a.data {
            drives.push(loader.load(spec, false)?);
        }
        for spec in &a.held_out {
            drives.push(loader.load(spec, true)?);
        }
        let base = match &a.robot {
            Some(r) => crate::config::load_robot(r).map_err(|e| e.to_string())?,
            None => loader
                .recorded_robot
                .take()
                .unwrap_or_else(RobotDescription::storm),
        };
        let mut params = CalibrateParams {
            fit: a.fit.clone(),
            max_evaluations: a.max_evaluations,
            min_material_s: a.min_material_s,
            predict: if a.exact_physics {
                calibrate::exact_physics()
            } else {
                Default::default()
            },
            ..CalibrateParams::default()
        };
        params.layout.every_s = a.every;
        let began = Instant::now();
        let last = Mutex::new(None::<Instant>);
        let progress = |done: usize, total: usize| {
            let now = Instant::now();
            let Ok(mut last) = last.lock() else { return };
            let finished = done >= total;
            if !finished && last.is_some_and(|l| now - l < std::time::Duration::from_millis(200)) {
                return;
            }
            *last = Some(now);
            progress_line(
                &format!(
                    "calibrating {} {done}/{total} evaluations, {:.0} s",
                    bar(done, total),
                    began.elapsed().as_secs_f64()
                ),
                finished,
            );
        };
        let result =
            calibrate::calibrate(&drives, &base, &params, &progress).map_err(|e| match e {
                calibrate::CalibrateError::World { .. } => Fail::failed(e),
                _ => Fail::Usage(e.to_string()),
            })?;
        for w in &result.warnings {
            eprintln!("calibrate: warning: {w}");
        }
        let mut robot = result.robot.clone();
        let sources: Vec<&str> = result.drives.iter().map(|d| d.source.as_str()).collect();
        let note = format!(
            "calibrated by `tracksight calibrate` from {} drive(s) ({}): 3 s held-out error \
             median {:.3} m before, {:.3} m after",
            sources.len(),
            sources.join(", "),
            result.held_out.before.median_3s_m,
            result.held_out.after.median_3s_m
        );
        robot.description = Some(match robot.description.take() {
            Some(d) => format!("{d} Then {note}."),
            None => format!("{}.", note[..1].to_uppercase() + &note[1..]),
        });
        let json = serde_json::to_string_pretty(&robot)
            .map_err(|e| Fail::failed(format!("cannot write the description: {e}")))?;
        std::fs::write(&a.out, json + "\n")
            .map_err(|e| Fail::failed(format!("cannot write {}: {e}", a.out.display())))?;
        Ok(result)
    })
}

#[derive(serde::Serialize)]
struct Simulated {
    out: PathBuf,
    samples: usize,
    duration_s: f64,
    final_pose: Option<[f64; 3]>,
}

pub fn simulate(a: &SimulateArgs) -> Result<(), Fail> {
    one_shot(|| {
        let terrain = Arc::new(crate::config::load_terrain(&a.terrain).map_err(|e| e.to_string())?);
        let robot = Arc::new(crate::config::load_robot(&a.robot).map_err(|e| e.to_string())?);
        let text = std::fs::read_to_string(&a.script)
            .map_err(|e| format!("cannot read {}: {e}", a.script.display()))?;
        let script = crate::lab::script::parse_script(&text)
            .map_err(|e| format!("{}: {e}", a.script.display()))?;
        let start = a.start.unwrap_or_else(|| terrain.start_pose());
        let params = crate::sim::SimParams {
            seed: a.seed,
            ..Default::default()
        };
        let drive = crate::lab::script::drive(terrain, robot, start, &script, params)
            .map_err(|e| format!("--start: {e}"))?;
        std::fs::write(&a.out, crate::lab::collect::to_csv(&drive))
            .map_err(|e| Fail::failed(format!("cannot write {}: {e}", a.out.display())))?;
        let s = &drive.samples;
        Ok(Simulated {
            out: a.out.clone(),
            samples: s.len(),
            duration_s: s.last().map_or(0.0, |l| l.t - s[0].t),
            final_pose: s.last().map(|l| [l.x, l.y, l.theta]),
        })
    })
}
