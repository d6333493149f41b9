//! What the control loop estimates from every measurement: the seed's slip EKF and the α,
//! β ADRC corrects with (refreshed at 10 Hz), and the terrain the classifier names from
//! the robot's motion. Plain state, told the time.

use super::types::{CmdSource, ControlParams, GroundClass, SlipStatus, TerrainClass};
use crate::classify::{data::Sample, Classifier, WindowState};
use crate::estimate::{AdrcParams, SlipEkf};
use crate::geom::Twist;
use crate::predict::Correction;
use crate::robot::Limits;
use crate::sim::RobotSample;
use std::sync::Arc;
use std::time::Instant;

pub struct Estimation {
    params: ControlParams,
    ekf: SlipEkf,
    /// Robot clock of the last measurement the EKF took (s).
    ekf_t: Option<f64>,
    /// ADRC on, and the α, β it corrects with.
    adrc_on: bool,
    snapshot: Option<SlipEkf>,
    refreshed: Option<Instant>,
    classifier: Option<Classifier>,
    terrain: Option<Arc<TerrainClass>>,
    /// The robot's motion over the ground, from its poses.
    ground: super::ground::GroundMotion,
}

impl Estimation {
    pub fn new(params: ControlParams) -> Self {
        Self {
            ekf: SlipEkf::new(params.ekf),
            classifier: params.terrain_model.clone().map(Classifier::new),
            params,
            ekf_t: None,
            adrc_on: false,
            snapshot: None,
            refreshed: None,
            terrain: None,
            ground: Default::default(),
        }
    }

    pub fn set_adrc(&mut self, on: bool) {
        self.adrc_on = on;
    }

    /// Starts again from nothing (the robot's pose jumped): the EKF, ADRC's α, β and the
    /// terrain window. The last terrain verdict stays on show until a new one.
    pub fn reset(&mut self) {
        self.ekf = SlipEkf::new(self.params.ekf);
        self.ekf_t = None;
        self.ground.reset();
        self.snapshot = None;
        self.refreshed = None;
        if let Some(c) = self.classifier.as_mut() {
            c.reset();
        }
    }

    /// A new measurement: the EKF predicts on the encoders and corrects on the pose; ADRC
    /// takes a fresh α, β when its refresh is due; the classifier takes the sample.
    pub fn push(&mut self, s: &RobotSample, now: Instant) {
        let dt = self.ekf_t.map_or(0.0, |t| s.t - t);
        self.ekf_t = Some(s.t);
        self.ground.push(s.t, &s.pose);
        self.ekf.predict(s.twist.v, s.twist.w, dt);
        self.ekf.correct([s.pose.x, s.pose.y, s.pose.yaw]);
        let due = self
            .refreshed
            .is_none_or(|at| now.duration_since(at) >= self.params.adrc_refresh);
        if due {
            self.refreshed = Some(now);
            self.snapshot = Some(self.ekf.clone());
        }
        let Some(c) = self.classifier.as_mut() else {
            return;
        };
        let m = c.model().clone();
        let out = c.push(&Sample {
            t: s.t,
            x: s.pose.x,
            y: s.pose.y,
            theta: s.pose.yaw,
            v: s.twist.v,
            omega: s.twist.w,
            tilt: Some([s.pose.roll, s.pose.pitch]),
        });
        self.terrain = Some(Arc::new(TerrainClass {
            scores: m
                .classes
                .iter()
                .cloned()
                .zip(out.scores.iter().copied())
                .collect(),
            label: out.label.clone(),
            alike: out.alike.clone(),
            score: out.score,
            window: out.window,
            filling: out.window == WindowState::Filling,
            have: out.have,
            need: out.need,
            distance: out.distance,
            threshold: m.familiarity.threshold,
            ground: out.ground.map(|[slope, unevenness]| GroundClass {
                slope_deg: slope.to_degrees(),
                unevenness,
                max_slope_deg: m.familiarity.ground.map(|g| g[0].to_degrees()),
                max_unevenness: m.familiarity.ground.map(|g| g[1]),
            }),
            t: s.t,
        }));
    }

    /// The α, β ADRC would correct `cmd` with now, if it is on.
    pub fn correction_for(&self, cmd: Twist) -> Option<Correction> {
        let est = self.snapshot.as_ref().filter(|_| self.adrc_on)?;
        let p = AdrcParams::default();
        let (alpha, beta) = est.trusted_for(cmd, self.ekf.pose()[2], p.max_rel);
        Some(Correction { alpha, beta })
    }

    /// `cmd` as ADRC modifies it when it is on: only a moving command that someone drives
    /// (a stop stays a stop).
    pub fn modify(&self, cmd: Twist, source: CmdSource, limits: &Limits) -> Twist {
        let moving = cmd.v.abs() > 1e-6 || cmd.w.abs() > 1e-6;
        let driven = matches!(
            source,
            CmdSource::Operator | CmdSource::Assist | CmdSource::AssistWait | CmdSource::Auto
        );
        match self.correction_for(cmd) {
            Some(c) if moving && driven => {
                let p = AdrcParams::default();
                let theta = self.ekf.pose()[2];
                crate::estimate::modify(cmd, theta, c.alpha, c.beta, &p, limits)
            }
            _ => cmd,
        }
    }

    pub fn slip(&self) -> SlipStatus {
        SlipStatus {
            enabled: self.adrc_on,
            alpha: self.ekf.alpha(),
            beta: self.ekf.beta(),
            sigma: self.ekf.sigma(),
        }
    }

    pub fn terrain(&self) -> Option<Arc<TerrainClass>> {
        self.terrain.clone()
    }

    /// The robot's speed along the ground and turn rate over the last second, from its
    /// poses (not its encoders), once it has half a second of them.
    pub fn ground(&self) -> Option<crate::geom::Twist> {
        self.ground.twist()
    }
}
