//! The track spheres against the ground, found on the terrain's height grid instead of by
//! parry's general trimesh-vs-convex path: a predictor's world only (`GroundContacts::Grid`).
//!
//! parry walks the mesh's BVH for each sphere, makes one manifold per triangle within reach
//! (up to 18 under a 4 cm sphere with rapier's 2 cm margin on a 5 cm grid), keeps each
//! normal in its edge's pseudo-normal cone, and rapier clusters them again: 40 % of a
//! prediction's time, and the solver's share grows with the manifolds. On a height grid the
//! triangles under a sphere are known from its position, and what the solver and the
//! tracks' friction need is where the sphere meets each distinct surface:
//!
//! - every triangle of the cells within reach is projected on (Ericson's closest point),
//!   but for cells whose bounding box is out of reach already (level ground beside the
//!   sphere);
//! - the closest point of all is a contact; another is kept only where it faces more than
//!   [`DISTINCT_SURFACE_DEG`] another way (the riser beside a tread, the two banks of a
//!   ditch), at most two;
//! - a contact inside a face takes the face's normal; one on an edge or a corner is parry's
//!   own sphere-triangle contact with the mesh's pseudo-normals (the lip of a ditch), worked
//!   out only for a contact that may be kept;
//! - a track is one collider, a compound of its spheres ([`super::tracks`]); the contacts of
//!   its spheres whose normals agree within [`SHARED_NORMAL_DEG`] share a manifold of up to
//!   [`MANIFOLD_POINTS`] points, which rapier solves as one constraint: on a regular grid,
//!   spheres on the same triangle have the same normal, and a track on a plane needs two
//!   constraints instead of seven;
//! - each point names its sphere and its rank (closest surface first) in its feature id
//!   ([`unpack_sphere`]), and takes the warm-start impulses of the point with the same name
//!   at the last step, as parry's own sphere contacts keep theirs.
//!
//! Checked against parry's contacts and the simulated robot in
//! `grid_sphere_contacts_are_as_close_to_the_simulated_robot_as_parrys`. Any other pair (the
//! hull or a track against an obstacle box) goes to parry's dispatcher.

use rapier3d::geometry::{ContactData, ContactManifold, ContactManifoldData};
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::parry::query::details::{
    contact_manifold_convex_ball, NormalConstraints, TypedWorkspaceData, WorkspaceData,
};
use rapier3d::parry::query::{
    ClosestPoints, Contact, ContactManifoldsWorkspace, NonlinearRigidMotion,
    PersistentQueryDispatcher, QueryDispatcher, ShapeCastHit, ShapeCastOptions, ShapeDistance,
    ShapeIntersection, TrackedContact, Unsupported,
};
use rapier3d::parry::shape::{Ball, Compound, FeatureId, PackedFeatureId, Shape, TriMesh};

/// Two contacts of a sphere are on distinct surfaces when their normals are this far apart.
pub const DISTINCT_SURFACE_DEG: f32 = 60.0;

/// At most this many surfaces under one sphere (a sphere in a V meets two).
const MAX_SURFACES: usize = 2;

/// Contacts of a track's spheres share a manifold (and its normal) when their normals are
/// this close. Spheres on one triangle, or on one plane, agree exactly.
pub const SHARED_NORMAL_DEG: f32 = 1.0;

/// Points of one manifold (rapier solves up to 4 as one constraint, and drops the rest).
/// Four: the friction takes each sphere's load from the tracks' least-norm spread
/// ([`super::friction::spread_loads`]), not from how rapier splits a manifold's impulse
/// among its points, so a track on a plane is two constraints instead of four at the same
/// turning. On the bench's fixed work that is 16 % fewer instructions than two points;
/// with the predictor's fifth substep (which it pays for) the evaluation's end error is
/// 3.75 cm mean, 6.60 cm p95, against 3.71 and 6.89 with two points and four substeps
/// (measured with a gripping track's pull-back at a fixed share per step; 3.84 and 6.52 cm
/// since it is a rate, [`super::tracks`]).
const MANIFOLD_POINTS: usize = 4;

/// A track's subshape in a manifold of several of its spheres: each point's feature id
/// names its sphere ([`unpack_sphere`]).
pub const MULTI_SPHERE: u32 = u32::MAX;

/// The feature id of sphere `sphere`'s contact of rank `rank` (0: its closest surface).
fn pack_sphere(sphere: usize, rank: usize) -> PackedFeatureId {
    PackedFeatureId::face((sphere * MAX_SURFACES + rank) as u32)
}

/// The sphere and the rank a grid contact's feature id names.
pub fn unpack_sphere(fid: PackedFeatureId) -> Option<(usize, usize)> {
    match fid.unpack() {
        FeatureId::Face(code) => {
            let code = code as usize;
            Some((code / MAX_SURFACES, code % MAX_SURFACES))
        }
        _ => None,
    }
}

/// The grid the ground mesh was built on ([`super::ground::collider`]): vertex (i, j) at
/// `origin + (i, j) * resolution`, cell (i, j) split into triangles `2 k` and `2 k + 1`,
/// `k = j (nx - 1) + i`.
#[derive(Debug, Clone, Copy)]
pub struct GridContacts {
    pub origin: [Real; 2],
    pub resolution: Real,
    pub nx: usize,
    pub ny: usize,
}

impl GridContacts {
    pub fn of(t: &crate::terrain::Terrain) -> Self {
        Self {
            origin: [t.origin[0] as Real, t.origin[1] as Real],
            resolution: t.resolution as Real,
            nx: t.nx,
            ny: t.ny,
        }
    }

    /// Whether `mesh` is this grid's mesh.
    fn fits(&self, mesh: &TriMesh) -> bool {
        self.nx >= 2
            && self.ny >= 2
            && mesh.vertices().len() == self.nx * self.ny
            && mesh.indices().len() == 2 * (self.nx - 1) * (self.ny - 1)
    }

    /// The cells (i0..=i1, j0..=j1) under a disc of radius `reach` at (x, y), clamped to the
    /// grid; `None` when the disc is off it.
    fn cells(&self, x: Real, y: Real, reach: Real) -> Option<[usize; 4]> {
        let (cx, cy) = ((self.nx - 1) as Real, (self.ny - 1) as Real);
        let u0 = ((x - reach - self.origin[0]) / self.resolution).floor();
        let u1 = ((x + reach - self.origin[0]) / self.resolution).floor();
        let v0 = ((y - reach - self.origin[1]) / self.resolution).floor();
        let v1 = ((y + reach - self.origin[1]) / self.resolution).floor();
        if !(u1 >= 0.0 && v1 >= 0.0 && u0 < cx && v0 < cy) {
            return None;
        }
        let clamp = |u: Real, n: Real| u.clamp(0.0, n - 1.0) as usize;
        Some([clamp(u0, cx), clamp(u1, cx), clamp(v0, cy), clamp(v1, cy)])
    }

    /// The sphere `ball` at `pos` (in the mesh's frame) against the mesh: every triangle
    /// within reach by its closest point, merged to up to [`MAX_SURFACES`] contacts, the
    /// closest first (on an edge or a corner, parry's own contact with the mesh's
    /// pseudo-normals).
    fn surfaces(
        &self,
        mesh: &TriMesh,
        pos: &Pose,
        ball: &Ball,
        prediction: Real,
    ) -> ([Surface; MAX_SURFACES], usize) {
        let none = Surface {
            ground_point: Vector::ZERO,
            ball_point: Vector::ZERO,
            gap: 0.0,
            normal: Vector::Z,
            triangle: 0,
        };
        let mut found = [none; MAX_SURFACES];
        let mut n = 0;
        let c = pos.translation;
        let Some([i0, i1, j0, j1]) = self.cells(c.x, c.y, ball.radius + prediction) else {
            return (found, 0);
        };
        // Every triangle within reach, by its plain closest point: (gap, normal out of the
        // ground, triangle, the point inside its face). The cells' corners beyond reach are
        // skipped; a finer grid only means more of them.
        let reach = ball.radius + prediction;
        let vertices = mesh.vertices();
        NEAR.with_borrow_mut(|near| {
            near.clear();
            for j in j0..=j1 {
                let y0 = self.origin[1] + j as Real * self.resolution;
                let dy = (y0 - c.y).max(c.y - (y0 + self.resolution)).max(0.0);
                for i in i0..=i1 {
                    let x0 = self.origin[0] + i as Real * self.resolution;
                    let dx = (x0 - c.x).max(c.x - (x0 + self.resolution)).max(0.0);
                    let dxy2 = dx * dx + dy * dy;
                    if dxy2 > reach * reach {
                        continue;
                    }
                    // A cell's triangles lie within its box: a sphere beside a cell of
                    // level ground (most of those within reach) is farther from them than
                    // from the box, by its height alone.
                    let v = j * self.nx + i;
                    let z = [v, v + 1, v + self.nx, v + self.nx + 1].map(|v| vertices[v].z);
                    let (lo, hi) = (
                        z[0].min(z[1]).min(z[2].min(z[3])),
                        z[0].max(z[1]).max(z[2].max(z[3])),
                    );
                    let dz = (lo - c.z).max(c.z - hi).max(0.0);
                    if dxy2 + dz * dz > reach * reach {
                        continue;
                    }
                    let k = (j * (self.nx - 1) + i) as u32;
                    for t in [2 * k, 2 * k + 1] {
                        let tri = mesh.triangle(t);
                        let (point, on_face) = closest_on_triangle(c, tri.a, tri.b, tri.c);
                        let d = c - point;
                        let len = d.length();
                        let gap = len - ball.radius;
                        if gap <= prediction && len > 1e-6 {
                            near.push((gap, d / len, t, on_face.then_some(point)));
                        }
                    }
                }
            }
            near.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            // The closest contact of all, and others only where they face another way (the
            // riser beside a tread, the two banks of a ditch). A point on an edge or a corner
            // is parry's contact there, its normal kept within the mesh's pseudo-normal cone
            // (the lip of a ditch), worked out only for a contact that may be kept.
            let distinct = DISTINCT_SURFACE_DEG.to_radians().cos();
            let is_new = |found: &[Surface], normal: Vector| {
                found.iter().all(|f| f.normal.dot(normal) < distinct)
            };
            for &(gap, normal, t, inside) in near.iter() {
                if n == MAX_SURFACES {
                    break;
                }
                if !is_new(&found[..n], normal) {
                    continue;
                }
                let surface = match inside {
                    Some(p) => Some(Surface {
                        ground_point: p,
                        ball_point: pos.rotation.inverse() * -normal * ball.radius,
                        gap,
                        normal,
                        triangle: t,
                    }),
                    None => on_edge(mesh, t, pos, ball, prediction),
                };
                if let Some(s) = surface.filter(|s| is_new(&found[..n], s.normal)) {
                    found[n] = s;
                    n += 1;
                }
            }
        });
        (found, n)
    }

    /// The spheres of a track (`track` at `pos` in the mesh's frame) against the mesh, into
    /// `manifolds`: the contacts whose normals agree within [`SHARED_NORMAL_DEG`] share a
    /// manifold of up to [`MANIFOLD_POINTS`].
    fn track_manifolds(
        &self,
        mesh: &TriMesh,
        track: &Compound,
        pos: &Pose,
        prediction: Real,
        flipped: bool,
        manifolds: &mut Vec<ContactManifold>,
    ) {
        let shared = SHARED_NORMAL_DEG.to_radians().cos();
        let to_track = pos.rotation.inverse();
        OLD.with_borrow_mut(|old| {
            // The last step's points, by name, for their warm-start impulses.
            old.clear();
            for m in manifolds.iter() {
                old.extend(m.points.iter().map(|p| {
                    let fid = if flipped { p.fid1 } else { p.fid2 };
                    (fid, p.data)
                }));
            }
            let mut used = 0;
            for (i, (at, shape)) in track.shapes().iter().enumerate() {
                let Some(ball) = shape.as_ball() else {
                    continue;
                };
                let (found, n) = self.surfaces(mesh, &(*pos * *at), ball, prediction);
                for (rank, f) in found[..n].iter().enumerate() {
                    let fid = pack_sphere(i, rank);
                    let mut contact = TrackedContact::flipped(
                        f.ground_point,
                        *at * f.ball_point,
                        PackedFeatureId::face(f.triangle),
                        fid,
                        f.gap,
                        flipped,
                    );
                    if let Some((_, data)) = old.iter().find(|(k, _)| *k == fid) {
                        contact.data = *data;
                    }
                    let g = (0..used).find(|&g| {
                        let m: &ContactManifold = &manifolds[g];
                        let normal = if flipped { m.local_n2 } else { m.local_n1 };
                        m.points.len() < MANIFOLD_POINTS && normal.dot(f.normal) >= shared
                    });
                    let g = match g {
                        Some(g) => g,
                        None => {
                            if used == manifolds.len() {
                                manifolds.push(ContactManifold::with_data(
                                    0,
                                    0,
                                    ContactManifoldData::default(),
                                ));
                            }
                            let m = &mut manifolds[used];
                            m.points.clear();
                            m.subshape_poses = None;
                            let (n_ground, n_track) = (f.normal, to_track * -f.normal);
                            if flipped {
                                (m.subshape1, m.subshape2) = (MULTI_SPHERE, f.triangle);
                                (m.local_n1, m.local_n2) = (n_track, n_ground);
                            } else {
                                (m.subshape1, m.subshape2) = (f.triangle, MULTI_SPHERE);
                                (m.local_n1, m.local_n2) = (n_ground, n_track);
                            }
                            used += 1;
                            used - 1
                        }
                    };
                    manifolds[g].points.push(contact);
                }
            }
            manifolds.truncate(used);
        });
    }
}

/// The point of triangle (a, b, c) closest to `p`, and whether it is inside the face (not on
/// an edge or a corner): Ericson's Voronoi-region walk (Real-Time Collision Detection,
/// 5.1.5). A grid's triangles are never degenerate, which parry's general projection also
/// guards against at twice the cost.
fn closest_on_triangle(p: Vector, a: Vector, b: Vector, c: Vector) -> (Vector, bool) {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, false);
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (b, false);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return (a + ab * (d1 / (d1 - d3)), false);
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (c, false);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return (a + ac * (d2 / (d2 - d6)), false);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, false);
    }
    let denom = 1.0 / (va + vb + vc);
    (a + ab * (vb * denom) + ac * (vc * denom), true)
}

/// parry's sphere contact with triangle `t` of `mesh`, its normal kept within the mesh's
/// pseudo-normal cone.
fn on_edge(mesh: &TriMesh, t: u32, pos: &Pose, ball: &Ball, prediction: Real) -> Option<Surface> {
    let cone = mesh.triangle_normal_constraints(t);
    let cone = cone.as_ref().map(|c| c as &dyn NormalConstraints);
    SCRATCH.with_borrow_mut(|scratch| {
        scratch.points.clear();
        contact_manifold_convex_ball(
            pos,
            &mesh.triangle(t),
            ball,
            cone,
            None,
            prediction,
            scratch,
            false,
        );
        let contact = scratch.points.first()?;
        Some(Surface {
            ground_point: contact.local_p1,
            ball_point: contact.local_p2,
            gap: contact.dist,
            normal: scratch.local_n1,
            triangle: t,
        })
    })
}

/// One sphere-ground contact.
#[derive(Debug, Clone, Copy)]
struct Surface {
    /// On the ground, in the mesh's frame.
    ground_point: Vector,
    /// On the sphere, in the sphere's frame.
    ball_point: Vector,
    /// Between the two, along the normal (m; negative: penetrating).
    gap: Real,
    /// Out of the ground, in the mesh's frame.
    normal: Vector,
    triangle: u32,
}

/// A triangle within a sphere's reach: the gap, the normal out of the ground, the
/// triangle, and the closest point when it is inside the face.
type Near = (Real, Vector, u32, Option<Vector>);

thread_local! {
    /// One triangle's manifold, reused.
    static SCRATCH: std::cell::RefCell<ContactManifold> = std::cell::RefCell::new(ContactManifold::new());
    /// The triangles within a sphere's reach, reused.
    static NEAR: std::cell::RefCell<Vec<Near>> = const { std::cell::RefCell::new(Vec::new()) };
    /// A track's contacts at the last step, by name, reused.
    static OLD: std::cell::RefCell<Vec<(PackedFeatureId, ContactData)>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl QueryDispatcher for GridContacts {
    fn intersection_test(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
    ) -> Result<ShapeIntersection, Unsupported> {
        Err(Unsupported)
    }

    fn distance(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
    ) -> Result<ShapeDistance, Unsupported> {
        Err(Unsupported)
    }

    fn contact(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: Real,
    ) -> Result<Option<Contact>, Unsupported> {
        Err(Unsupported)
    }

    fn closest_points(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: Real,
    ) -> Result<ClosestPoints, Unsupported> {
        Err(Unsupported)
    }

    fn cast_shapes(
        &self,
        _: &Pose,
        _: Vector,
        _: &dyn Shape,
        _: &dyn Shape,
        _: ShapeCastOptions,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        Err(Unsupported)
    }

    fn cast_shapes_nonlinear(
        &self,
        _: &NonlinearRigidMotion,
        _: &dyn Shape,
        _: &NonlinearRigidMotion,
        _: &dyn Shape,
        _: Real,
        _: Real,
        _: bool,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        Err(Unsupported)
    }
}

impl PersistentQueryDispatcher<ContactManifoldData, ContactData> for GridContacts {
    fn contact_manifolds(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
        manifolds: &mut Vec<ContactManifold>,
        workspace: &mut Option<ContactManifoldsWorkspace>,
    ) -> Result<(), Unsupported> {
        // The mesh first: `pos` is the track's pose in the mesh's frame.
        let (mesh, track, pos, flipped) = match (
            g1.as_trimesh(),
            g2.as_compound(),
            g2.as_trimesh(),
            g1.as_compound(),
        ) {
            (Some(m), Some(c), _, _) => (m, c, *pos12, false),
            (_, _, Some(m), Some(c)) => (m, c, pos12.inverse(), true),
            _ => return Err(Unsupported),
        };
        let balls = track
            .shapes()
            .iter()
            .all(|(at, s)| s.as_ball().is_some() && at.rotation.is_near_identity());
        if !self.fits(mesh) || !balls {
            return Err(Unsupported);
        }
        // A workspace marks the pair as one whose manifolds come and go, so that rapier
        // rebuilds its solver graph for them as it does for parry's own mesh contacts.
        if workspace.is_none() {
            *workspace = Some(ContactManifoldsWorkspace(Box::new(Marker)));
        }
        self.track_manifolds(mesh, track, &pos, prediction, flipped, manifolds);
        Ok(())
    }

    fn contact_manifold_convex_convex(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: Option<&dyn NormalConstraints>,
        _: Option<&dyn NormalConstraints>,
        _: Real,
        _: &mut ContactManifold,
    ) -> Result<(), Unsupported> {
        Err(Unsupported)
    }
}

/// The workspace of a sphere-ground pair: nothing to keep, only there to be there.
#[derive(Debug, Clone, Copy)]
struct Marker;

impl WorkspaceData for Marker {
    fn as_typed_workspace_data(&self) -> TypedWorkspaceData<'_> {
        TypedWorkspaceData::Custom
    }

    fn clone_dyn(&self) -> Box<dyn WorkspaceData> {
        Box::new(Marker)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rapier3d::parry::query::PointQueryWithLocation;
    use rapier3d::parry::shape::{Triangle, TrianglePointLocation};

    #[test]
    fn the_closest_point_on_a_triangle_is_parrys() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut faces = 0;
        for _ in 0..20_000 {
            let mut v = || {
                Vector::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.3..0.3),
                )
            };
            let (a, b, c, p) = (v(), v(), v(), v());
            let tri = Triangle::new(a, b, c);
            if tri.normal().is_none() {
                continue;
            }
            let (point, on_face) = closest_on_triangle(p, a, b, c);
            let (proj, at) = tri.project_local_point_and_get_location(p, false);
            assert!(
                (point - proj.point).length() < 1e-4,
                "{p:?} on ({a:?}, {b:?}, {c:?}): {point:?} against parry's {:?}",
                proj.point
            );
            // Where parry calls it the face, so do we (up to points within rounding of an
            // edge, which parry may put on either side).
            let parry_face = matches!(at, TrianglePointLocation::OnFace(..));
            if parry_face != on_face {
                let edge_gap = [(a, b), (b, c), (c, a)]
                    .iter()
                    .map(|&(s, e)| {
                        let d = e - s;
                        let t = ((point - s).dot(d) / d.length_squared()).clamp(0.0, 1.0);
                        (point - (s + d * t)).length()
                    })
                    .fold(f32::INFINITY, f32::min);
                assert!(
                    edge_gap < 1e-4,
                    "{p:?}: face {on_face}, parry's {parry_face}"
                );
            }
            faces += usize::from(on_face);
        }
        assert!(
            faces > 2_000,
            "only {faces} points inside a face: a weak test"
        );
    }
}
