//! Coulomb friction between the tracks and the ground, solved exactly for one rigid body.
//!
//! Why not rapier's friction: its solver clamps each contact's friction impulse to the
//! friction disc after a step in the contact's effective-mass metric, so a sliding contact
//! far from the centre of mass is pushed along `M·slip`, not against the slip. For a
//! skid-steering robot every contact slides, and the error is large: STORM turned in place
//! at 0.78 of the no-slip rate where Coulomb friction gives about 0.6 (and real tracked
//! robots 0.5 to 0.7). Rapier still solves the normal forces; this module turns them into
//! friction.
//!
//! The method is the principle of maximal dissipation: the body's post-friction velocity
//! `x = (v, ω)` minimises
//!
//! `E(x) = ½ (x − x̂)ᵀ M (x − x̂) + Σ_i μ_i J_i · sqrt(|s_i(x)|² + ε²)`
//!
//! where `x̂` is the velocity before friction (gravity included), `M` the body's mass and
//! world inertia, `J_i` the normal impulse of contact `i` over the step, and
//! `s_i = P_i (v + ω × r_i + b_i)` the slip of the track surface over the ground there
//! (`b_i` the belt's velocity relative to the chassis, `P_i` the projection on the contact
//! plane). With `ε → 0` the minimiser is Coulomb's law with sticking and sliding; `E` is
//! strictly convex, so Newton's method with a backtracking line search converges.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// One track contact, in world coordinates.
#[derive(Debug, Clone, Copy)]
pub struct TrackContact {
    /// Contact point minus the body's centre of mass (m).
    pub lever: Vector3<f64>,
    /// Two orthonormal directions of the contact plane: along the track, and across it.
    pub tangents: [Vector3<f64>; 2],
    /// Anisotropy: the friction bound is `limit · |(s_along, gain · s_across)|` (1 for plain
    /// Coulomb; a larger gain resists sliding sideways more).
    pub across_gain: f64,
    /// Velocity of the track surface relative to the chassis at the contact (m/s).
    pub belt: Vector3<f64>,
    /// Friction coefficient times normal impulse over the step (N·s).
    pub limit: f64,
}

impl TrackContact {
    /// The scaled slip's Jacobian rows `[t_j, r × t_j]` and offsets `t_j · belt`
    /// (`t_1` times the gain).
    #[inline]
    fn rows(&self) -> ([Vector6<f64>; 2], [f64; 2]) {
        let row = |t: &Vector3<f64>| {
            let m = self.lever.cross(t);
            Vector6::new(t.x, t.y, t.z, m.x, m.y, m.z)
        };
        let t0 = self.tangents[0];
        let t1 = self.tangents[1] * self.across_gain;
        (
            [row(&t0), row(&t1)],
            [t0.dot(&self.belt), t1.dot(&self.belt)],
        )
    }
}

/// Newton stops when its step changes the velocity by less than this (m/s, rad/s).
const NEWTON_TOL: f64 = 1e-6;

/// Slip speed below which a contact counts as sticking (m/s): the regularisation ε.
pub const STICK_MPS: f64 = 1e-4;

/// A contact slipping slower than this after the solve is gripping the ground (m/s).
pub const GRIP_MPS: f64 = 2e-3;

/// A loaded contact as the solve sees it: the scaled slip's Jacobian rows, their offsets
/// and the contact's limit.
type Row = ([Vector6<f64>; 2], [f64; 2], f64);

thread_local! {
    /// The loaded contacts' rows, reused.
    static ROWS: std::cell::RefCell<Vec<Row>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The rigid body friction acts on, as the step leaves it before friction.
#[derive(Debug, Clone, Copy)]
pub struct Body {
    /// Mass (kg).
    pub mass: f64,
    /// Inertia about the centre of mass, in world axes (kg·m²).
    pub inertia_world: Matrix3<f64>,
    /// Linear velocity before friction, gravity included (m/s).
    pub lin: Vector3<f64>,
    /// Angular velocity before friction (rad/s).
    pub ang: Vector3<f64>,
}

/// Returns the friction impulse's change of `body`'s (linear, angular) velocity, and writes
/// each contact's slip speed afterwards into `slips` (m/s; infinite for a contact without
/// load). `guess` is a change to start from (the last step's): used when it is better than
/// none.
///
/// The slip is worked in the contact plane's two scaled directions: a contact's Jacobian
/// is 2 x 6, and its Hessian term `c/ρ Jᵀ (I − σσᵀ/ρ²) J` three rank-one updates.
pub fn solve(
    body: &Body,
    contacts: &[TrackContact],
    guess: (Vector3<f64>, Vector3<f64>),
    slips: &mut Vec<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let Body { mass, lin, ang, .. } = *body;
    slips.clear();
    if contacts.iter().all(|c| c.limit <= 0.0) {
        slips.resize(contacts.len(), f64::INFINITY);
        return (Vector3::zeros(), Vector3::zeros());
    }
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * mass));
    m.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&body.inertia_world);
    let x0 = Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z);
    let (gl, ga) = guess;
    let guess = Vector6::new(gl.x, gl.y, gl.z, ga.x, ga.y, ga.z);
    let x = ROWS.with_borrow_mut(|rows| {
        rows.clear();
        rows.extend(contacts.iter().filter(|c| c.limit > 0.0).map(|c| {
            let (a, b) = c.rows();
            (a, b, c.limit)
        }));
        minimise(&m, x0, x0 + guess, rows)
    });
    let d = x - x0;
    slips.extend(contacts.iter().map(|c| {
        if c.limit > 0.0 {
            let ([a0, a1], [b0, b1]) = c.rows();
            (a0.dot(&x) + b0).hypot((a1.dot(&x) + b1) / c.across_gain)
        } else {
            f64::INFINITY
        }
    }));
    (
        Vector3::new(d[0], d[1], d[2]),
        Vector3::new(d[3], d[4], d[5]),
    )
}

/// Newton's method with a backtracking line search on `E`, from `x0` or `start`, whichever
/// is lower.
fn minimise(m: &Matrix6<f64>, x0: Vector6<f64>, start: Vector6<f64>, rows: &[Row]) -> Vector6<f64> {
    let eps2 = STICK_MPS * STICK_MPS;
    let energy = |x: &Vector6<f64>| -> f64 {
        let d = x - x0;
        let mut e = 0.5 * d.dot(&(m * d));
        for ([a0, a1], [b0, b1], c) in rows {
            let (s0, s1) = (a0.dot(x) + b0, a1.dot(x) + b1);
            e += c * (s0 * s0 + s1 * s1 + eps2).sqrt();
        }
        e
    };
    let mut x = x0;
    let mut e = energy(&x);
    let es = energy(&start);
    if es < e {
        (x, e) = (start, es);
    }
    for _ in 0..40 {
        let mut g = m * (x - x0);
        let mut h = *m;
        // The contacts' Hessian terms, lower triangle by columns.
        let mut lower = [0.0; 21];
        for ([a0, a1], [b0, b1], c) in rows {
            let (s0, s1) = (a0.dot(&x) + b0, a1.dot(&x) + b1);
            let rho2 = s0 * s0 + s1 * s1 + eps2;
            let rho = rho2.sqrt();
            let k = c / rho;
            g += (a0 * s0 + a1 * s1) * k;
            // k (I − σσᵀ/ρ²), 2 x 2: H += [a0 a1] D [a0 a1]ᵀ.
            let (d00, d01, d11) = (
                k * (1.0 - s0 * s0 / rho2),
                -k * s0 * s1 / rho2,
                k * (1.0 - s1 * s1 / rho2),
            );
            let mut at = 0;
            for col in 0..6 {
                let (u, w) = (a0[col], a1[col]);
                let (p, q) = (d00 * u + d01 * w, d01 * u + d11 * w);
                for row in col..6 {
                    lower[at] += a0[row] * p + a1[row] * q;
                    at += 1;
                }
            }
        }
        let mut at = 0;
        for col in 0..6 {
            for row in col..6 {
                h[(row, col)] += lower[at];
                h[(col, row)] = h[(row, col)];
                at += 1;
            }
        }
        let Some(chol) = h.cholesky() else { break };
        let dx = -chol.solve(&g);
        let slope = g.dot(&dx);
        if slope > -1e-14 {
            break;
        }
        // Backtracking (Armijo) line search.
        let mut t = 1.0;
        let mut accepted = false;
        for _ in 0..30 {
            let xn = x + dx * t;
            let en = energy(&xn);
            if en <= e + 1e-4 * t * slope {
                x = xn;
                e = en;
                accepted = true;
                break;
            }
            t *= 0.5;
        }
        if !accepted || (dx * t).norm() < NEWTON_TOL {
            break;
        }
    }
    x
}

/// At most this many contacts are spread (the rest keep rapier's loads); a robot has 14.
pub const MOST_SPREAD: usize = 64;

/// The normal impulses a rigid body's contacts carry, made determinate: the least-norm loads
/// (`Σ J_i²` smallest) that give the body the same push as rapier's (`Σ J_i [n_i; r_i × n_i]`,
/// force and moment), none negative. Rewrites `impulses` in place; each contact is
/// `(normal, lever)` (world: unit normal out of the ground, contact point minus the centre
/// of mass).
///
/// A body on more than three contacts is statically indeterminate: any spread of the loads
/// with the same resultant moves it the same way, and rapier's two sweeps of its
/// Gauss-Seidel solver leave whichever spread the order of its constraints happens to give
/// (one pair per sphere or one per track, the spheres taken rear first or front first).
/// The friction of each contact follows its load, so the turning did too. The least-norm
/// spread is what the solver approaches with many sweeps and a little compliance in every
/// contact (a rigid plate on a uniform elastic bed: the pressure under a track varies
/// linearly along it), and it does not depend on the order.
pub fn spread_loads(contacts: &[(Vector3<f64>, Vector3<f64>)], impulses: &mut [f64]) {
    let n = contacts.len().min(impulses.len()).min(MOST_SPREAD);
    if n < 2 {
        return;
    }
    let row = |k: usize| {
        let (normal, lever) = contacts[k];
        let m = lever.cross(&normal);
        Vector6::new(normal.x, normal.y, normal.z, m.x, m.y, m.z)
    };
    let wrench: Vector6<f64> = (0..n).map(|k| row(k) * impulses[k].max(0.0)).sum();
    let mut active = [false; MOST_SPREAD];
    for (k, a) in active.iter_mut().enumerate().take(n) {
        *a = impulses[k] > 0.0;
    }
    // An active set: contacts the least-norm spread would pull on are let go, in turn.
    for _ in 0..n {
        let mut m = Matrix6::zeros();
        for k in (0..n).filter(|&k| active[k]) {
            let a = row(k);
            m += a * a.transpose();
        }
        // On level ground the sideways force and the yaw moment have no rows: a touch of
        // regularisation leaves them at zero.
        let eps = 1e-12 * m.trace().max(1e-12);
        m += Matrix6::identity() * eps;
        let Some(chol) = m.cholesky() else { return };
        let y = chol.solve(&wrench);
        let mut pulled = false;
        for (k, a) in active.iter_mut().enumerate().take(n) {
            if *a && row(k).dot(&y) < 0.0 {
                *a = false;
                pulled = true;
            }
        }
        if !pulled {
            for (k, j) in impulses.iter_mut().enumerate().take(n) {
                *j = if active[k] { row(k).dot(&y) } else { 0.0 };
            }
            return;
        }
        if !active[..n].iter().any(|&a| a) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact(x: f64, y: f64, belt_x: f64, limit: f64) -> TrackContact {
        TrackContact {
            lever: Vector3::new(x, y, 0.0),
            tangents: [Vector3::x(), Vector3::y()],
            across_gain: 1.0,
            belt: Vector3::new(belt_x, 0.0, 0.0),
            limit,
        }
    }

    #[test]
    fn a_sliding_block_feels_mu_n_against_its_slip() {
        // One contact under the centre of mass, sliding at 1 m/s along x and y: the
        // impulse is mu·J against the slip, whatever the inertia.
        let c = TrackContact {
            lever: Vector3::new(0.0, 0.0, 0.0),
            tangents: [Vector3::x(), Vector3::y()],
            across_gain: 1.0,
            belt: Vector3::zeros(),
            limit: 0.1,
        };
        let (dv, dw) = solve(
            &Body {
                mass: 1.0,
                inertia_world: Matrix3::identity(),
                lin: Vector3::new(1.0, 1.0, 0.0),
                ang: Vector3::zeros(),
            },
            &[c],
            (Vector3::zeros(), Vector3::zeros()),
            &mut Vec::new(),
        );
        let expect = -Vector3::new(1.0, 1.0, 0.0).normalize() * 0.1;
        assert!((dv - expect).norm() < 1e-6, "{dv:?}");
        assert!(dw.norm() < 1e-9);
    }

    #[test]
    fn enough_friction_sticks_exactly() {
        let c = TrackContact {
            lever: Vector3::zeros(),
            tangents: [Vector3::x(), Vector3::y()],
            across_gain: 1.0,
            belt: Vector3::zeros(),
            limit: 10.0,
        };
        let (dv, _) = solve(
            &Body {
                mass: 2.0,
                inertia_world: Matrix3::identity(),
                lin: Vector3::new(0.3, -0.2, 0.0),
                ang: Vector3::zeros(),
            },
            &[c],
            (Vector3::zeros(), Vector3::zeros()),
            &mut Vec::new(),
        );
        // Stops (to within the regularisation) and no more.
        assert!((dv - Vector3::new(-0.3, 0.2, 0.0)).norm() < 1e-3, "{dv:?}");
    }

    #[test]
    fn belts_drive_the_body_when_grip_allows() {
        // Belts moving backwards relative to the chassis at 0.5 m/s push it forward to 0.5.
        let cs: Vec<_> = [-0.1, 0.1]
            .iter()
            .flat_map(|&x| [contact(x, 0.1, -0.5, 5.0), contact(x, -0.1, -0.5, 5.0)])
            .collect();
        let (dv, dw) = solve(
            &Body {
                mass: 9.0,
                inertia_world: Matrix3::identity() * 0.2,
                lin: Vector3::zeros(),
                ang: Vector3::zeros(),
            },
            &cs,
            (Vector3::zeros(), Vector3::zeros()),
            &mut Vec::new(),
        );
        assert!((dv.x - 0.5).abs() < 1e-3 && dv.y.abs() < 1e-6, "{dv:?}");
        assert!(dw.norm() < 1e-6);
    }

    #[test]
    fn ground_that_grips_more_across_the_track_resists_sliding_sideways_more() {
        // Sliding sideways at 1 m/s with a lateral gain of 2: the bound is twice mu·J.
        let c = TrackContact {
            lever: Vector3::zeros(),
            tangents: [Vector3::x(), Vector3::y()],
            across_gain: 2.0,
            belt: Vector3::zeros(),
            limit: 0.1,
        };
        let mut slips = Vec::new();
        let (dv, _) = solve(
            &Body {
                mass: 1.0,
                inertia_world: Matrix3::identity(),
                lin: Vector3::new(0.0, 1.0, 0.0),
                ang: Vector3::zeros(),
            },
            &[c],
            (Vector3::zeros(), Vector3::zeros()),
            &mut slips,
        );
        assert!((dv - Vector3::new(0.0, -0.2, 0.0)).norm() < 1e-6, "{dv:?}");
        // Along the track, as plain Coulomb; the slip is reported unscaled.
        let (dv, _) = solve(
            &Body {
                mass: 1.0,
                inertia_world: Matrix3::identity(),
                lin: Vector3::new(1.0, 0.0, 0.0),
                ang: Vector3::zeros(),
            },
            &[c],
            (Vector3::zeros(), Vector3::zeros()),
            &mut slips,
        );
        assert!((dv - Vector3::new(-0.1, 0.0, 0.0)).norm() < 1e-6, "{dv:?}");
        assert!((slips[0] - 0.9).abs() < 1e-6, "{slips:?}");
    }

    #[test]
    fn a_start_from_the_last_step_changes_nothing_but_the_work() {
        let cs: Vec<_> = [-0.1, 0.1]
            .iter()
            .flat_map(|&x| [contact(x, 0.1, -0.5, 0.3), contact(x, -0.1, 0.4, 0.3)])
            .collect();
        let run = |guess| {
            solve(
                &Body {
                    mass: 9.0,
                    inertia_world: Matrix3::identity() * 0.2,
                    lin: Vector3::new(0.1, 0.0, 0.0),
                    ang: Vector3::new(0.0, 0.0, 0.2),
                },
                &cs,
                guess,
                &mut Vec::new(),
            )
        };
        let (v0, w0) = run((Vector3::zeros(), Vector3::zeros()));
        // From a good guess and from a bad one: the same minimum.
        for guess in [
            (v0, w0),
            (Vector3::new(3.0, -2.0, 1.0), Vector3::new(0.0, 4.0, -1.0)),
        ] {
            let (v, w) = run(guess);
            assert!(
                (v - v0).norm() < 1e-5 && (w - w0).norm() < 1e-5,
                "{v:?} {w:?}"
            );
        }
    }
}
