//! The rapier3d model of a tracked robot on a terrain: one world, cheap to clone.
//!
//! Owns the physics world (terrain heightfield, obstacle boxes, the robot body) and the
//! command path a real robot's firmware runs: limits -> Eq. 5.3 -> motor speed loops with a
//! time constant and a speed limit -> tracks. Both the embedded simulated robot and the
//! predictor build their world here, from the same [`RobotDescription`].
//!
//! How the tracks work: each track is a row of spheres on the chassis body. Rapier solves
//! their normal forces (with zero friction); [`friction`] then applies Coulomb friction
//! between each sphere's belt surface, running at the track speed, and the ground under it,
//! with the friction of the material at that point. Slip is what Coulomb friction makes of
//! it, never scripted. The motor torque limit caps the friction a track can use
//! (`min(mu, F_max / N)` with the static load `N`), which binds only for robots whose motors
//! are weaker than their grip.
//!
//! Frames: world z up; body x forward, y left, z up, origin on the tracks' ground line
//! under the centre of the footprint. Roll and pitch follow REP 103 (pitch > 0 = nose down).
//!
//! Must not: do IO, spawn threads, or know about tokio.

use crate::geom::{Pose, Twist};
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use rapier3d::math::glamx::EulerRot;
use rapier3d::prelude::*;
use std::sync::Arc;

mod ball_ground;
mod belly;
mod friction;
mod ground;
mod params;
mod tracks;

pub use params::{GroundContacts, HullGround, PhysicsParams};

/// What a collider is, stored in its `user_data`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Part {
    Ground = 1,
    Obstacle = 2,
    LeftTrack = 3,
    RightTrack = 4,
    Hull = 5,
}

impl Part {
    fn of(data: u128) -> Option<Part> {
        Some(match data & 0xff {
            1 => Part::Ground,
            2 => Part::Obstacle,
            3 => Part::LeftTrack,
            4 => Part::RightTrack,
            5 => Part::Hull,
            _ => return None,
        })
    }
}

/// What the robot's hull touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Contact {
    /// The terrain itself: the belly on a ridge or a step (high centering).
    Ground,
    /// An obstacle.
    Obstacle,
    /// Not touching, but nearer an obstacle than the predictor's clearance (a margin for
    /// the model's errors): the predictor's judgement, never a physical contact.
    Near,
}

/// Why the world could not be built or the robot placed in it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlaceError {
    #[error(
        "({x:.2}, {y:.2}) is off the terrain, which spans x {x0:.2}..{x1:.2}, y {y0:.2}..{y1:.2}"
    )]
    OffMap {
        x: f64,
        y: f64,
        x0: f64,
        x1: f64,
        y0: f64,
        y1: f64,
    },
    #[error("({x:.2}, {y:.2}) puts the robot inside obstacle {index}")]
    InObstacle { x: f64, y: f64, index: usize },
    /// The terrain could not be made a collision mesh: no world is simulated on ground it
    /// does not have (no flat plane in its place).
    #[error("the terrain cannot be simulated: its collision mesh was refused ({0})")]
    Ground(String),
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Grip {
    point: nalgebra::Vector3<f64>,
    belt: nalgebra::Vector3<f64>,
    slip: nalgebra::Vector3<f64>,
}

/// A tracked robot in a physics world. `Clone` copies the whole world (the heightfield
/// shape is shared), which is how the predictor forks a settled state cheaply.
pub struct RobotWorld {
    robot: Arc<RobotDescription>,
    params: PhysicsParams,
    integration: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    terrain: Arc<Terrain>,
    chassis: RigidBodyHandle,
    /// Friction cap from the motor torque limit.
    max_mu: f64,
    /// The ground under this robot's tracks: each of the terrain's regions, then the
    /// default ground (the terrain's materials with the robot's [`Grip`](crate::robot::Grip)).
    surfaces: Arc<[crate::terrain::Surface]>,
    /// Principal moments of inertia of the body (body axes).
    inertia: [f64; 3],
    /// Per track contact sphere while it grips the ground: its last contact point, belt
    /// velocity and the slip it has accumulated since it gripped. The friction solve pulls
    /// that slip back, so that a gripping track does not creep (a parked robot stays put).
    anchors: Vec<Option<Grip>>,
    /// Actual track surface speeds [left, right] (m/s) out of the motor loops.
    track_mps: [f64; 2],
    /// The pose before the last step.
    last_pose: Pose,
    /// The robot was just moved: the narrow phase's contacts are stale for one step.
    fresh: bool,
    time_s: f64,
    /// The friction solve's buffers.
    scratch: tracks::Scratch,
    /// The highest ground by block, for a checked hull's quick test.
    blocks: Option<Arc<belly::HeightBlocks>>,
    /// The lowest ground of the terrain (m).
    lowest_ground: f64,
}

impl Clone for RobotWorld {
    fn clone(&self) -> Self {
        Self {
            robot: self.robot.clone(),
            params: self.params,
            integration: self.integration,
            pipeline: PhysicsPipeline::new(),
            islands: self.islands.clone(),
            broad_phase: self.broad_phase.clone(),
            narrow_phase: self.narrow_phase.clone(),
            bodies: self.bodies.clone(),
            colliders: self.colliders.clone(),
            impulse_joints: self.impulse_joints.clone(),
            multibody_joints: self.multibody_joints.clone(),
            soft_bodies: self.soft_bodies.clone(),
            ccd: self.ccd.clone(),
            terrain: self.terrain.clone(),
            chassis: self.chassis,
            max_mu: self.max_mu,
            surfaces: self.surfaces.clone(),
            inertia: self.inertia,
            anchors: self.anchors.clone(),
            track_mps: self.track_mps,
            last_pose: self.last_pose,
            fresh: self.fresh,
            time_s: self.time_s,
            scratch: self.scratch.clone(),
            blocks: self.blocks.clone(),
            lowest_ground: self.lowest_ground,
        }
    }
}

fn v3(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as f32, y as f32, z as f32)
}

impl RobotWorld {
    /// Builds the terrain and the robot, resting at rest at `start` (x, y, yaw).
    pub fn new(
        terrain: Arc<Terrain>,
        robot: Arc<RobotDescription>,
        params: PhysicsParams,
        start: crate::geom::PlanarPose,
    ) -> Result<RobotWorld, PlaceError> {
        let mut world = Self::unplaced(terrain, robot, params)?;
        world.place(start)?;
        Ok(world)
    }

    /// Builds the terrain and the robot without putting the robot anywhere in particular:
    /// a template that [`set_state`](Self::set_state) places before the first step.
    pub fn unplaced(
        terrain: Arc<Terrain>,
        robot: Arc<RobotDescription>,
        params: PhysicsParams,
    ) -> Result<RobotWorld, PlaceError> {
        let integration = Self::integration(&params);
        let mut colliders = ColliderSet::new();
        let mut bodies = RigidBodySet::new();
        Self::insert_ground(&mut colliders, &terrain)?;
        let (chassis, inertia) = Self::insert_robot(&mut bodies, &mut colliders, &robot, &params);
        let m = robot.chassis.mass_kg;
        let max_mu = robot.max_track_force_n() / (m * params.gravity_mps2 / 2.0);
        let inertia_f64 = [inertia.x as f64, inertia.y as f64, inertia.z as f64];
        let robot_contacts = robot.tracks.contact_points;
        let surfaces = Self::surfaces(&terrain, &robot);
        Ok(RobotWorld {
            robot,
            params,
            integration,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: Self::narrow_phase(&params, &terrain),
            bodies,
            colliders,
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            chassis,
            max_mu,
            surfaces,
            inertia: inertia_f64,
            anchors: vec![None; 2 * robot_contacts],
            track_mps: [0.0; 2],
            last_pose: Pose::default(),
            fresh: true,
            time_s: 0.0,
            scratch: tracks::Scratch::default(),
            blocks: (params.hull_ground == HullGround::Checked)
                .then(|| Arc::new(belly::HeightBlocks::of(&terrain))),
            lowest_ground: terrain.height_range().0,
            terrain,
        })
    }

    /// Rapier's integration parameters for `params`.
    fn integration(params: &PhysicsParams) -> IntegrationParameters {
        let grid = params.ground_contacts == GroundContacts::Grid;
        IntegrationParameters {
            dt: params.dt_s as f32,
            num_solver_iterations: params.solver_iterations.max(1),
            // Rapier's friction acts only where the hull touches something; a checked hull
            // ends its prediction there, so until then the simplified model is exact.
            friction_model: if params.hull_ground == HullGround::Checked {
                FrictionModel::Simplified
            } else {
                FrictionModel::Coulomb
            },
            // The grid's manifolds are one surface each already: clustering them again
            // would merge a track's into one of four points.
            contact_clustering: !grid,
            max_ccd_substeps: usize::from(params.ccd),
            ..IntegrationParameters::default()
        }
    }

    /// Inserts the ground and the obstacles of `terrain`.
    fn insert_ground(colliders: &mut ColliderSet, terrain: &Terrain) -> Result<(), PlaceError> {
        // Ground and obstacles in groups of their own, so that a checked hull meets only
        // the obstacles.
        let groups = |g| InteractionGroups::new(g, Group::ALL, InteractionTestMode::And);
        let ground = ground::collider(terrain)?
            .user_data(Part::Ground as u128)
            .collision_groups(groups(Group::GROUP_1));
        colliders.insert(ground);
        for o in &terrain.obstacles {
            let b = ColliderBuilder::cuboid(
                (o.size[0] / 2.0) as f32,
                (o.size[1] / 2.0) as f32,
                (o.size[2] / 2.0) as f32,
            )
            .translation(v3(o.center[0], o.center[1], o.center[2]))
            .rotation(v3(0.0, 0.0, o.yaw))
            .friction(terrain.default_friction as f32)
            .collision_groups(groups(Group::GROUP_2))
            .user_data(Part::Obstacle as u128);
            colliders.insert(b);
        }
        Ok(())
    }

    /// Inserts the robot: its chassis body with the tracks' colliders and the hull's.
    /// Returns the chassis body and its inertia.
    fn insert_robot(
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        robot: &RobotDescription,
        params: &PhysicsParams,
    ) -> (RigidBodyHandle, Vector) {
        // The robot: one rigid body; mass and inertia of a uniform box of the chassis
        // size, centred at the stated COM height.
        let ch = robot.chassis;
        let (l, w, h, m) = (ch.length_m, ch.width_m, ch.height_m, ch.mass_kg);
        let inertia = v3(
            m * (w * w + h * h) / 12.0,
            m * (l * l + h * h) / 12.0,
            m * (l * l + w * w) / 12.0,
        );
        let body = RigidBodyBuilder::dynamic()
            .additional_mass_properties(MassProperties::new(
                v3(0.0, 0.0, ch.com_height_m),
                m as f32,
                inertia,
            ))
            .can_sleep(false)
            .build();
        let chassis = bodies.insert(body);
        for track in tracks::colliders(robot, params.ground_contacts) {
            colliders.insert_with_parent(track, chassis, bodies);
        }
        let hull_h = h - ch.ground_clearance_m;
        let hull =
            ColliderBuilder::cuboid((l / 2.0) as f32, (w / 2.0) as f32, (hull_h / 2.0) as f32)
                .translation(v3(0.0, 0.0, ch.ground_clearance_m + hull_h / 2.0))
                .density(0.0)
                .friction(0.5)
                .active_events(ActiveEvents::empty())
                .collision_groups(match params.hull_ground {
                    HullGround::Contact => InteractionGroups::default(),
                    HullGround::Checked => {
                        InteractionGroups::new(Group::ALL, Group::GROUP_2, InteractionTestMode::And)
                    }
                })
                .user_data(Part::Hull as u128);
        colliders.insert_with_parent(hull, chassis, bodies);
        (chassis, inertia)
    }

    /// The surface of each region of `terrain` as `robot`'s tracks grip it, then of the
    /// ground outside every region.
    fn surfaces(terrain: &Terrain, robot: &RobotDescription) -> Arc<[crate::terrain::Surface]> {
        terrain
            .regions
            .iter()
            .map(|r| robot.grip_on(&r.material).apply(r.surface))
            .chain(std::iter::once(robot.grip_on("default").apply(
                crate::terrain::Surface::coulomb(terrain.default_friction),
            )))
            .collect()
    }

    /// The narrow phase: rapier's own, or with the grid's ball-ground contacts first.
    fn narrow_phase(params: &PhysicsParams, terrain: &Terrain) -> NarrowPhase {
        match params.ground_contacts {
            GroundContacts::Parry => NarrowPhase::new(),
            GroundContacts::Grid => {
                NarrowPhase::with_query_dispatcher(rapier3d::parry::query::QueryDispatcher::chain(
                    ball_ground::GridContacts::of(terrain),
                    rapier3d::parry::query::DefaultQueryDispatcher,
                ))
            }
        }
    }

    pub fn terrain(&self) -> &Arc<Terrain> {
        &self.terrain
    }

    /// The lowest ground of the terrain (m): below it the robot has fallen off.
    pub fn lowest_ground(&self) -> f64 {
        self.lowest_ground
    }

    pub fn robot(&self) -> &Arc<RobotDescription> {
        &self.robot
    }

    pub fn params(&self) -> PhysicsParams {
        self.params
    }

    /// Scales the friction of every ground the tracks meet by `factor` (> 0): one of the
    /// futures of an ensemble, on ground that grips more or less than its material's
    /// nominal friction. The motor torque cap stays.
    pub fn scale_friction(&mut self, factor: f64) {
        if !(factor.is_finite() && factor > 0.0) || factor == 1.0 {
            return;
        }
        self.surfaces = self
            .surfaces
            .iter()
            .map(|s| crate::terrain::Surface {
                friction: s.friction * factor,
                ..*s
            })
            .collect();
    }

    /// Simulated time since the world was built (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Puts the robot at rest on the ground at (x, y) heading `yaw`: z, roll and pitch come
    /// from the ground under the footprint, then the robot settles for a moment.
    pub fn place(&mut self, at: crate::geom::PlanarPose) -> Result<(), PlaceError> {
        self.set_state(at, Twist::ZERO, [0.0; 2])?;
        let settle_steps = (0.4 / self.params.dt_s).ceil() as usize;
        for _ in 0..settle_steps {
            self.step(Twist::ZERO);
        }
        self.time_s = 0.0;
        Ok(())
    }

    /// [`place`](Self::place) with the clock running on: a mission's robot put back at the
    /// start after a failure.
    pub fn put_back(&mut self, at: crate::geom::PlanarPose) -> Result<(), PlaceError> {
        let t = self.time_s;
        self.place(at)?;
        self.time_s = t;
        Ok(())
    }

    /// Puts the robot on the ground at (x, y) heading `yaw` (z, roll and pitch from the
    /// ground under the footprint) moving at `twist` with its tracks at `track_mps`, without
    /// settling: how a prediction starts from a measured state.
    pub fn set_state(
        &mut self,
        at: crate::geom::PlanarPose,
        twist: Twist,
        track_mps: [f64; 2],
    ) -> Result<(), PlaceError> {
        let terrain = self.terrain.clone();
        let b = terrain.bounds();
        let [half_l, half_w] = self.robot.chassis.half_extents();
        let corners = at.rectangle([half_l, half_w]);
        if corners.iter().any(|&(x, y)| !terrain.contains(x, y)) {
            return Err(PlaceError::OffMap {
                x: at.x,
                y: at.y,
                x0: b[0],
                x1: b[2],
                y0: b[1],
                y1: b[3],
            });
        }
        for (index, o) in terrain.obstacles.iter().enumerate() {
            if o.overlaps(&corners) {
                return Err(PlaceError::InObstacle {
                    x: at.x,
                    y: at.y,
                    index,
                });
            }
        }
        // Plane through the footprint: pitch from front/back, roll from left/right.
        // Corners front-left, front-right, rear-right, rear-left.
        let h = corners.map(|(x, y)| terrain.height_at(x, y));
        let front = (h[0] + h[1]) / 2.0;
        let back = (h[2] + h[3]) / 2.0;
        let left = (h[0] + h[3]) / 2.0;
        let right = (h[1] + h[2]) / 2.0;
        let pitch = -((front - back) / (2.0 * half_l)).atan();
        let roll = ((left - right) / (2.0 * half_w)).atan();
        let rot = Rotation::from_euler(EulerRot::ZYX, at.yaw as f32, pitch as f32, roll as f32);
        // Lowest body height at which no track contact point is below the ground.
        let half_sep = self.robot.geometric_separation_m() / 2.0;
        let mut z = f64::NEG_INFINITY;
        for x in self.robot.contact_xs_m() {
            for y in [-half_sep, half_sep] {
                let o = rot * v3(x, y, 0.0);
                let (wx, wy) = (at.x + o.x as f64, at.y + o.y as f64);
                z = z.max(terrain.height_at(wx, wy) - o.z as f64);
            }
        }
        let pose = rapier3d::math::Pose::from_parts(v3(at.x, at.y, z + 0.002), rot);
        let body = &mut self.bodies[self.chassis];
        body.set_position(pose, true);
        let forward = rot * Vector::X;
        body.set_linvel(forward * twist.v as f32, true);
        body.set_angvel(v3(0.0, 0.0, twist.w), true);
        self.track_mps = track_mps;
        self.anchors.iter_mut().for_each(|a| *a = None);
        self.scratch = tracks::Scratch::default();
        // Last step's contacts belong to wherever the robot was before: no friction from them.
        self.fresh = true;
        self.last_pose = self.pose();
        self.time_s = 0.0;
        Ok(())
    }

    /// Advances one step of `dt_s` with the motors tracking `cmd` through Eq. 5.3.
    ///
    /// `cmd` is expected to be within limits already (the control path clamps it); the
    /// motors still saturate at `tracks.max_speed_mps`.
    pub fn step(&mut self, cmd: Twist) {
        let target = self.robot.track_speeds(self.robot.track_rates(cmd));
        let tau = self.robot.tracks.response_time_s;
        let k = 1.0 - (-self.params.dt_s / tau).exp();
        let vmax = self.robot.tracks.max_speed_mps;
        for (s, t) in self.track_mps.iter_mut().zip(target) {
            let t = if t.is_finite() {
                t.clamp(-vmax, vmax)
            } else {
                0.0
            };
            *s += (t - *s) * k;
        }
        let gravity = v3(0.0, 0.0, -self.params.gravity_mps2);
        self.last_pose = self.pose();
        if self.fresh {
            self.fresh = false;
        } else {
            self.apply_track_friction(gravity);
        }
        self.pipeline.step(
            gravity,
            &self.integration,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
        self.time_s += self.params.dt_s;
    }

    /// The body's orientation, in f64.
    fn rotation(&self) -> nalgebra::UnitQuaternion<f64> {
        let q = self.bodies[self.chassis].rotation();
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        ))
    }

    /// The body's pose in the world (ground-line origin; REP 103 angles).
    pub fn pose(&self) -> Pose {
        let b = &self.bodies[self.chassis];
        let t = b.translation();
        let (yaw, pitch, roll) = b.rotation().to_euler(EulerRot::ZYX);
        Pose {
            x: t.x as f64,
            y: t.y as f64,
            z: t.z as f64,
            roll: roll as f64,
            pitch: pitch as f64,
            yaw: yaw as f64,
        }
    }

    /// The body's true motion over the last step: forward speed along its heading and yaw
    /// rate, from how its pose moved (rapier's post-step velocity includes corrections that
    /// did not move the body).
    pub fn ground_twist(&self) -> Twist {
        let p = self.pose();
        let dt = self.params.dt_s;
        let (dx, dy) = (p.x - self.last_pose.x, p.y - self.last_pose.y);
        Twist {
            v: (dx * p.yaw.cos() + dy * p.yaw.sin()) / dt,
            w: crate::geom::wrap_angle(p.yaw - self.last_pose.yaw) / dt,
        }
    }

    /// Track surface speeds [left, right] (m/s): what the encoders see.
    pub fn track_speeds_mps(&self) -> [f64; 2] {
        self.track_mps
    }

    /// What the hull (anything but the tracks' ground contact) touches now: an obstacle if
    /// any, else the ground (the belly on a ridge: high centering), else nothing.
    pub fn hull_contact(&self) -> Option<Contact> {
        self.touching(false)
    }

    /// What the robot collides with now, as a referee counts it: an obstacle touched by any
    /// part (hull or tracks), else the ground under the hull, else nothing.
    pub fn collision(&self) -> Option<Contact> {
        self.touching(true)
    }

    fn touching(&self, tracks_too: bool) -> Option<Contact> {
        let mut found = None;
        for pair in self.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let a = Part::of(self.colliders[pair.collider1].user_data);
            let b = Part::of(self.colliders[pair.collider2].user_data);
            let track = |p: Option<Part>| matches!(p, Some(Part::LeftTrack | Part::RightTrack));
            let other = match (a, b) {
                (Some(Part::Hull), o) | (o, Some(Part::Hull)) => o,
                (t, Some(Part::Obstacle)) if tracks_too && track(t) => Some(Part::Obstacle),
                (Some(Part::Obstacle), t) if tracks_too && track(t) => Some(Part::Obstacle),
                _ => continue,
            };
            // Touching, not merely within rapier's speculative margin (a hull passing
            // centimetres above a kink in the ground is not a collision).
            // A referee also counts what the solver pushes against (it holds a body pushed
            // on a wall some millimetres off it at 100 Hz).
            // The gap to an obstacle is measured afresh: rapier keeps a pair's contact
            // geometry while the two barely move relative to each other, so a robot held
            // still against a wall reads the gap it had when it arrived (16 mm, not 0).
            let pushed = tracks_too
                && pair
                    .manifolds()
                    .iter()
                    .any(|m| m.points.iter().any(|p| p.data.impulse > 0.0));
            let touching = pushed
                || match other {
                    Some(Part::Obstacle) => {
                        let (c1, c2) = (
                            &self.colliders[pair.collider1],
                            &self.colliders[pair.collider2],
                        );
                        rapier3d::parry::query::distance(
                            c1.position(),
                            c1.shape(),
                            c2.position(),
                            c2.shape(),
                        )
                        .is_ok_and(|d| d.distance <= HULL_TOUCH_M)
                    }
                    _ => pair
                        .manifolds()
                        .iter()
                        .any(|m| m.points.iter().any(|p| p.dist <= HULL_TOUCH_M)),
                };
            match (touching, other) {
                (true, Some(Part::Obstacle)) => return Some(Contact::Obstacle),
                (true, Some(Part::Ground)) => found = Some(Contact::Ground),
                _ => {}
            }
        }
        if found.is_none() && self.params.hull_ground == HullGround::Checked {
            let t = self.bodies[self.chassis].translation();
            let pos = nalgebra::Vector3::new(t.x as f64, t.y as f64, t.z as f64);
            let belly = belly::Belly {
                half: self.robot.chassis.half_extents(),
                height: self.robot.chassis.ground_clearance_m,
            };
            let (rot, touch) = (self.rotation(), HULL_TOUCH_M as f64);
            let clear = self
                .blocks
                .as_ref()
                .is_some_and(|b| belly.clear_of(b, &rot, &pos, touch));
            if !clear && belly.touches(&self.terrain, &rot, &pos, touch) {
                found = Some(Contact::Ground);
            }
        }
        found
    }
}

/// A hull contact closer than this (m; negative = penetrating) is a collision. Rapier's
/// solver holds a hull pushed against a wall about 3 mm off it, while its speculative
/// contacts (the hull's motion over a 1/30 s step) reach 20 mm above a kink in the ground.
const HULL_TOUCH_M: f32 = 0.005;

#[cfg(test)]
mod tests;
