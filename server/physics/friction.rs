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
    /// Unit normal, out of the ground.
    pub normal: Vector3<f64>,
    /// Velocity of the track surface relative to the chassis at the contact (m/s).
    pub belt: Vector3<f64>,
    /// Friction coefficient times normal impulse over the step (N·s).
    pub limit: f64,
    /// Anisotropy: the friction bound is `limit · |scale · s|` (identity for plain Coulomb;
    /// a larger gain across the track resists sliding sideways more). Symmetric.
    pub scale: Matrix3<f64>,
}

/// Slip speed below which a contact counts as sticking (m/s): the regularisation ε.
pub const STICK_MPS: f64 = 1e-4;

/// A contact slipping slower than this after the solve is gripping the ground (m/s).
pub const GRIP_MPS: f64 = 2e-3;

/// Returns the friction impulse's change of (linear, angular) velocity, and each contact's
/// slip speed afterwards (m/s; infinite for a contact without load).
pub fn solve(
    mass: f64,
    inertia_world: &Matrix3<f64>,
    lin: Vector3<f64>,
    ang: Vector3<f64>,
    contacts: &[TrackContact],
) -> (Vector3<f64>, Vector3<f64>, Vec<f64>) {
    if contacts.iter().all(|c| c.limit <= 0.0) {
        return (
            Vector3::zeros(),
            Vector3::zeros(),
            vec![f64::INFINITY; contacts.len()],
        );
    }
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * mass));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(inertia_world);
    let x0 = Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z);
    let eps2 = STICK_MPS * STICK_MPS;

    // s_i = P_i (v − [r_i]× ω + b_i): a 3x6 Jacobian per contact.
    let jacobian = |c: &TrackContact| {
        let p = Matrix3::identity() - c.normal * c.normal.transpose();
        let mut j = nalgebra::Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&p);
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-p * c.lever.cross_matrix()));
        (j, p * c.belt, c.limit)
    };
    // The energy sees the scaled slip `scale · s` (an elliptic friction bound). `JᵀJ` is
    // kept: the Hessian of a contact's term is `c/ρ (JᵀJ − uuᵀ/ρ²)` with `u = Jᵀs`, far
    // cheaper than `Jᵀ K J` at every iteration.
    let jac: Vec<_> = contacts
        .iter()
        .filter(|c| c.limit > 0.0)
        .map(|c| {
            let (j, b, l) = jacobian(c);
            (c.scale * j, c.scale * b, l)
        })
        .collect();
    let jtj: Vec<Matrix6<f64>> = jac.iter().map(|(j, _, _)| j.transpose() * j).collect();

    let energy = |x: &Vector6<f64>| -> f64 {
        let d = x - x0;
        let mut e = 0.5 * d.dot(&(m * d));
        for (j, b, c) in &jac {
            let s = j * x + b;
            e += c * (s.norm_squared() + eps2).sqrt();
        }
        e
    };

    let mut x = x0;
    let mut e = energy(&x);
    for _ in 0..40 {
        let mut g = m * (x - x0);
        let mut h = m;
        for ((j, b, c), jtj) in jac.iter().zip(&jtj) {
            let s = j * x + b;
            let rho2 = s.norm_squared() + eps2;
            let rho = rho2.sqrt();
            let u = j.transpose() * s;
            g += u * (c / rho);
            h += (jtj - u * u.transpose() / rho2) * (c / rho);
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
        if !accepted || (dx * t).norm() < 1e-9 {
            break;
        }
    }
    let d = x - x0;
    let slips = contacts
        .iter()
        .map(|c| {
            if c.limit > 0.0 {
                let (j, b, _) = jacobian(c);
                (j * x + b).norm()
            } else {
                f64::INFINITY
            }
        })
        .collect();
    (
        Vector3::new(d[0], d[1], d[2]),
        Vector3::new(d[3], d[4], d[5]),
        slips,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact(x: f64, y: f64, belt_x: f64, limit: f64) -> TrackContact {
        TrackContact {
            lever: Vector3::new(x, y, 0.0),
            normal: Vector3::z(),
            belt: Vector3::new(belt_x, 0.0, 0.0),
            limit,
            scale: Matrix3::identity(),
        }
    }

    #[test]
    fn a_sliding_block_feels_mu_n_against_its_slip() {
        // One contact under the centre of mass, sliding at 1 m/s along x and y: the
        // impulse is mu·J against the slip, whatever the inertia.
        let c = TrackContact {
            lever: Vector3::new(0.0, 0.0, 0.0),
            normal: Vector3::z(),
            belt: Vector3::zeros(),
            limit: 0.1,
            scale: Matrix3::identity(),
        };
        let (dv, dw, _) = solve(
            1.0,
            &Matrix3::identity(),
            Vector3::new(1.0, 1.0, 0.0),
            Vector3::zeros(),
            &[c],
        );
        let expect = -Vector3::new(1.0, 1.0, 0.0).normalize() * 0.1;
        assert!((dv - expect).norm() < 1e-6, "{dv:?}");
        assert!(dw.norm() < 1e-9);
    }

    #[test]
    fn enough_friction_sticks_exactly() {
        let c = TrackContact {
            lever: Vector3::zeros(),
            normal: Vector3::z(),
            belt: Vector3::zeros(),
            limit: 10.0,
            scale: Matrix3::identity(),
        };
        let (dv, _, _) = solve(
            2.0,
            &Matrix3::identity(),
            Vector3::new(0.3, -0.2, 0.0),
            Vector3::zeros(),
            &[c],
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
        let (dv, dw, _) = solve(
            9.0,
            &(Matrix3::identity() * 0.2),
            Vector3::zeros(),
            Vector3::zeros(),
            &cs,
        );
        assert!((dv.x - 0.5).abs() < 1e-3 && dv.y.abs() < 1e-6, "{dv:?}");
        assert!(dw.norm() < 1e-6);
    }
}
