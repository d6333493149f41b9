//! The tunables of a physics world.

/// Tunables of the simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsParams {
    /// Integration step (s). Default 1/100.
    pub dt_s: f64,
    /// Velocity solver iterations per step. Default 4 (rapier's default).
    pub solver_iterations: usize,
    /// Gravity (m/s²). Default 9.81.
    pub gravity_mps2: f64,
    /// How the hull meets the ground. Default [`HullGround::Contact`].
    pub hull_ground: HullGround,
    /// How the track spheres' ground contacts are found. Default [`GroundContacts::Parry`].
    pub ground_contacts: GroundContacts,
    /// Whether rapier's continuous collision detection runs (its automatic sweeps of fast
    /// bodies). Default on. A predictor turns it off: the robot moves 3 cm in one of its
    /// steps, less than a track sphere's radius, and the sweeps were 5 % of a prediction.
    pub ccd: bool,
}

/// How the track spheres' ground contacts are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GroundContacts {
    /// parry's own trimesh contacts, one manifold per triangle within reach, each normal
    /// corrected by the mesh's pseudo-normals (the simulated robot: the reference).
    #[default]
    Parry,
    /// On the height grid ([`super::ball_ground`]): the triangles under each sphere, one contact
    /// per distinct surface; each track one compound collider whose spheres on a common
    /// surface share a manifold ([`super::tracks`]). The predictor's, at less than half the
    /// cost.
    Grid,
}

/// How the hull meets the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HullGround {
    /// A rapier contact: the belly on a ridge carries the robot (the simulated robot).
    #[default]
    Contact,
    /// Only found ([`super::RobotWorld::hull_contact`] from the height grid, [`super::belly`]): the hull
    /// passes through the ground, which is right up to the moment it touches; what a
    /// prediction needs, as it ends there, at a quarter less cost per step.
    Checked,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        Self {
            dt_s: 1.0 / 100.0,
            solver_iterations: 4,
            gravity_mps2: 9.81,
            hull_ground: HullGround::Contact,
            ground_contacts: GroundContacts::Parry,
            ccd: true,
        }
    }
}
