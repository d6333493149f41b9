//! The tracks: their colliders, and the Coulomb friction between them and what they touch
//! ([`super::friction`]), from the normal impulses rapier solved at the last step.
//!
//! Each track is a row of spheres. The simulated robot gives every sphere a collider of its
//! own, so that parry finds its contacts as for any ball. A predictor's world
//! ([`GroundContacts::Grid`]) makes each track one collider, a compound of its spheres:
//! [`super::ball_ground`] then puts the spheres that meet the ground on a common surface in
//! one manifold, and rapier solves one constraint for two of them instead of one for each.
//! A contact's sphere is the manifold's subshape for parry's own manifolds (against an
//! obstacle), and is in the point's feature id for the grid's ([`sphere_of`]).

use super::ball_ground::{self, MULTI_SPHERE};
use super::{friction, v3, Grip, GroundContacts, Part, RobotWorld};
use crate::robot::RobotDescription;
use nalgebra::Vector3;
use rapier3d::prelude::*;

/// Rapier's vector in f64.
fn na(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// One sphere's contact with one collider over the last step.
#[derive(Debug, Clone, Copy)]
pub(super) struct SphereContact {
    /// Index among all spheres: `2 x` along the track, `+ 1` on the right.
    pub k: usize,
    pub left: bool,
    /// The sphere's centre (world).
    pub center: Vector3<f64>,
    /// Out of what it touches (world): the normal of its closest surface.
    pub out_of_ground: Vector3<f64>,
    /// Normal impulse over the step (N·s).
    pub impulse: f64,
    /// What it touches.
    pub other: Option<Part>,
}

impl SphereContact {
    /// Where a sphere of `radius` touches: below its centre, along its surface's normal.
    fn ground_point(&self, radius: f64) -> Vector3<f64> {
        self.center - self.out_of_ground * radius
    }
}

/// Buffers of the friction solve, kept from step to step (nothing allocated per step).
#[derive(Debug, Default)]
pub(super) struct Scratch {
    spheres: Vec<SphereContact>,
    contacts: Vec<friction::TrackContact>,
    resisting: Vec<friction::TrackContact>,
    which: Vec<(usize, Grip)>,
    slips: Vec<f64>,
    seen: Vec<bool>,
    /// The last step's friction change of velocity (linear, angular).
    last: (Vector3<f64>, Vector3<f64>),
}

impl Clone for Scratch {
    /// Empty buffers (they hold nothing between steps) and the last change.
    fn clone(&self) -> Self {
        Self {
            last: self.last,
            ..Self::default()
        }
    }
}

/// The share of a gripping contact's slip pulled back in one step of `dt` (s): 20 % per
/// 1/100 s, the simulated robot's step, compounded over longer steps (67 % at the
/// predictor's 1/20 s), so that the grip holds with the same time constant (45 ms) at any
/// step. A fixed 20 % a step held five times more loosely at 1/20 s: on the `moderate`
/// hills, where the ground under a gripping track turns from step to step, the predictor
/// landed 5.3 to 5.6 cm (median at 3 s, two 300 s drives) off the simulated robot, against
/// 3.0 to 4.1 cm now. Exactly 0.2 at 1/100 s, where `1 - 0.8` would round differently.
fn grip_pull(dt: f64) -> f64 {
    const PULL: f64 = 0.2;
    const STEP_S: f64 = 0.01;
    if dt == STEP_S {
        PULL
    } else {
        1.0 - (1.0 - PULL).powf(dt / STEP_S)
    }
}

/// The sphere index of `k` along a track on one side.
fn index(along: usize, left: bool) -> usize {
    2 * along + usize::from(!left)
}

/// The sphere of a contact point of a track's compound, from the manifold's subshape or,
/// for a manifold of several spheres, from the point's feature id.
fn sphere_of(
    subshape: u32,
    fid: rapier3d::parry::shape::PackedFeatureId,
) -> Option<(usize, usize)> {
    if subshape == MULTI_SPHERE {
        ball_ground::unpack_sphere(fid)
    } else {
        Some((subshape as usize, 0))
    }
}

/// The colliders of both tracks, attached to the chassis.
pub(super) fn colliders(
    robot: &RobotDescription,
    contacts: GroundContacts,
) -> Vec<ColliderBuilder> {
    let r = robot.tracks.sprocket_diameter_m / 2.0;
    let half_sep = robot.geometric_separation_m() / 2.0;
    let xs = robot.contact_xs_m();
    let track = |shape: SharedShape, data: u128| {
        ColliderBuilder::new(shape)
            .density(0.0)
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .user_data(data)
    };
    let sides = [(Part::LeftTrack, half_sep), (Part::RightTrack, -half_sep)];
    match contacts {
        GroundContacts::Parry => xs
            .iter()
            .enumerate()
            .flat_map(|(i, &x)| {
                sides.map(|(side, y)| {
                    let k = index(i, side == Part::LeftTrack) as u128;
                    track(SharedShape::ball(r as f32), side as u128 | k << 8)
                        .translation(v3(x, y, r))
                })
            })
            .collect(),
        GroundContacts::Grid => sides
            .iter()
            .map(|&(side, y)| {
                let balls = xs
                    .iter()
                    .map(|&x| {
                        (
                            rapier3d::math::Pose::from_translation(v3(x, y, r)),
                            SharedShape::ball(r as f32),
                        )
                    })
                    .collect();
                track(SharedShape::compound(balls), side as u128)
            })
            .collect(),
    }
}

impl RobotWorld {
    /// Every sphere's contact with each collider it touched over the last step.
    fn sphere_contacts(&self, out: &mut Vec<SphereContact>) {
        out.clear();
        for pair in self.narrow_phase.contact_pairs() {
            let p1 = Part::of(self.colliders[pair.collider1].user_data);
            let p2 = Part::of(self.colliders[pair.collider2].user_data);
            let (track, other, track_first) = match (p1, p2) {
                (Some(Part::LeftTrack | Part::RightTrack), o) => (pair.collider1, o, true),
                (o, Some(Part::LeftTrack | Part::RightTrack)) => (pair.collider2, o, false),
                _ => continue,
            };
            let col = &self.colliders[track];
            let left = Part::of(col.user_data) == Some(Part::LeftTrack);
            // The manifold's normal points out of collider 1.
            let outward = |n: Vector| {
                let n = na(n);
                if track_first {
                    -n
                } else {
                    n
                }
            };
            let Some(compound) = col.shape().as_compound() else {
                // A sphere of its own: all its manifolds' impulse, its first surface's normal.
                let impulse = pair.total_impulse_magnitude() as f64;
                let first = pair.manifolds().iter().find(|m| !m.points.is_empty());
                if let (true, Some(m)) = (impulse > 0.0, first) {
                    out.push(SphereContact {
                        k: (col.user_data >> 8) as usize,
                        left,
                        center: na(col.translation()),
                        out_of_ground: outward(m.data.normal),
                        impulse,
                        other,
                    });
                }
                continue;
            };
            // A track's compound: the impulse of each sphere's points, and the normal of its
            // closest surface (the lowest rank).
            let from = out.len();
            for m in pair.manifolds() {
                let subshape = if track_first {
                    m.subshape1
                } else {
                    m.subshape2
                };
                let normal = outward(m.data.normal);
                for p in &m.points {
                    let fid = if track_first { p.fid1 } else { p.fid2 };
                    let Some((along, rank)) = sphere_of(subshape, fid) else {
                        continue;
                    };
                    let k = index(along, left);
                    let impulse = p.data.impulse as f64;
                    match out[from..].iter_mut().find(|s| s.k == k) {
                        Some(s) => {
                            s.impulse += impulse;
                            if rank == 0 {
                                s.out_of_ground = normal;
                            }
                        }
                        None => {
                            let Some((at, _)) = compound.shapes().get(along) else {
                                continue;
                            };
                            out.push(SphereContact {
                                k,
                                left,
                                center: na(col.position() * at.translation),
                                out_of_ground: normal,
                                impulse,
                                other,
                            });
                        }
                    }
                }
            }
            // Unloaded spheres take no friction.
            let mut i = from;
            while i < out.len() {
                if out[i].impulse > 0.0 {
                    i += 1;
                } else {
                    out.swap_remove(i);
                }
            }
        }
    }

    /// Every sphere's contact over the last step ([`Self::sphere_contacts`]) with its load
    /// made determinate ([`friction::spread_loads`]): what the friction sees.
    fn loaded_spheres(&self, out: &mut Vec<SphereContact>) {
        self.sphere_contacts(out);
        let com = na(self.bodies[self.chassis].center_of_mass());
        let radius = self.robot.tracks.sprocket_diameter_m / 2.0;
        let n = out.len().min(friction::MOST_SPREAD);
        let mut levers = [(Vector3::zeros(), Vector3::zeros()); friction::MOST_SPREAD];
        let mut loads = [0.0; friction::MOST_SPREAD];
        for (k, s) in out.iter().take(n).enumerate() {
            levers[k] = (s.out_of_ground, s.ground_point(radius) - com);
            loads[k] = s.impulse;
        }
        friction::spread_loads(&levers[..n], &mut loads[..n]);
        for (s, &j) in out.iter_mut().zip(&loads[..n]) {
            s.impulse = j;
        }
    }

    /// Load on each track contact over the last step, as the friction sees it: (x along the
    /// body, y, normal force N).
    pub fn track_loads(&self) -> Vec<(f64, f64, f64)> {
        let mut spheres = Vec::new();
        self.loaded_spheres(&mut spheres);
        let xs = self.robot.contact_xs_m();
        let half_sep = self.robot.geometric_separation_m() / 2.0;
        spheres
            .iter()
            .map(|s| {
                let y = if s.left { half_sep } else { -half_sep };
                (xs[s.k / 2], y, s.impulse / self.params.dt_s)
            })
            .collect()
    }

    /// Coulomb friction of the tracks on what they touch, from last step's normal impulses
    /// (see [`friction`]); changes the body's velocity before rapier's step.
    pub(super) fn apply_track_friction(&mut self, gravity: Vector) {
        let mut scratch = std::mem::take(&mut self.scratch);
        self.track_friction(gravity, &mut scratch);
        self.scratch = scratch;
    }

    fn track_friction(&mut self, gravity: Vector, b: &mut Scratch) {
        let dt = self.params.dt_s;
        let pull = grip_pull(dt);
        let rot = self.rotation();
        let com = na(self.bodies[self.chassis].center_of_mass());
        let forward = rot * Vector3::x();
        let radius = self.robot.tracks.sprocket_diameter_m / 2.0;
        self.loaded_spheres(&mut b.spheres);
        b.contacts.clear();
        b.resisting.clear();
        b.which.clear();
        let default_ground = self.surfaces.len() - 1;
        for s in &b.spheres {
            let out_of_ground = s.out_of_ground;
            let point = s.ground_point(radius);
            let surface = match s.other {
                Some(Part::Ground) => {
                    let k = self.terrain.region_index_at(point.x, point.y);
                    self.surfaces[k.unwrap_or(default_ground)]
                }
                _ => self.surfaces[default_ground],
            };
            let mu = surface.friction.min(self.max_mu);
            let speed = self.track_mps[usize::from(!s.left)];
            // Along the track in the contact plane; the belt's ground run moves backwards.
            let along = forward - out_of_ground * forward.dot(&out_of_ground);
            let len = along.norm();
            if len < 1e-6 {
                continue;
            }
            let belt = -along * (speed * self.robot.tracks.speed_gain / len);
            // A gripping contact's slip since it gripped is pulled back (Baumgarte, at
            // [`grip_pull`]'s rate): the track's material under it must not move over the
            // ground.
            let slip = match self.anchors.get(s.k).copied().flatten() {
                Some(g) => {
                    let d = point - g.point + g.belt * dt;
                    let d = g.slip + (d - out_of_ground * d.dot(&out_of_ground));
                    if d.norm() < 0.02 {
                        d
                    } else {
                        Vector3::zeros()
                    }
                }
                None => Vector3::zeros(),
            };
            b.which.push((s.k, Grip { point, belt, slip }));
            // Across the track the ground may grip more or less than along it.
            let along_unit = along / len;
            let tangents = [along_unit, out_of_ground.cross(&along_unit)];
            b.contacts.push(friction::TrackContact {
                lever: point - com,
                tangents,
                across_gain: surface.lateral,
                belt: belt + slip * (pull / dt),
                limit: mu * s.impulse,
            });
            if surface.resistance > 0.0 {
                b.resisting.push(friction::TrackContact {
                    lever: point - com,
                    tangents,
                    across_gain: 1.0,
                    belt: Vector3::zeros(),
                    limit: surface.resistance * s.impulse,
                });
            }
        }
        // Deformation resistance acts beside the tracks' friction, after them in the list
        // (the slips that come back are zipped with the tracks' contacts only).
        b.contacts.extend_from_slice(&b.resisting);
        if b.contacts.is_empty() {
            self.anchors.iter_mut().for_each(|a| *a = None);
            return;
        }
        let body = &self.bodies[self.chassis];
        let i_body = nalgebra::Matrix3::from_diagonal(&Vector3::from(self.inertia));
        let r = rot.to_rotation_matrix();
        let i_world = r.matrix() * i_body * r.matrix().transpose();
        let before = friction::Body {
            mass: self.robot.chassis.mass_kg,
            inertia_world: i_world,
            lin: na(body.linvel()) + na(gravity) * dt,
            ang: na(body.angvel()),
        };
        let (dv, dw) = friction::solve(&before, &b.contacts, b.last, &mut b.slips);
        b.last = (dv, dw);
        b.seen.clear();
        b.seen.resize(self.anchors.len(), false);
        for (&(k, grip), &speed) in b.which.iter().zip(&b.slips) {
            if let Some(a) = self.anchors.get_mut(k) {
                b.seen[k] = true;
                *a = (speed < friction::GRIP_MPS).then_some(grip);
            }
        }
        for (a, &s) in self.anchors.iter_mut().zip(&b.seen) {
            if !s {
                *a = None;
            }
        }
        let body = &mut self.bodies[self.chassis];
        let to_v = |v: Vector3<f64>| v3(v.x, v.y, v.z);
        body.set_linvel(body.linvel() + to_v(dv), true);
        body.set_angvel(body.angvel() + to_v(dw), true);
    }
}
