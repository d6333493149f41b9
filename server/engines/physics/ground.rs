//! The terrain as rapier sees it: a triangle mesh of the height grid (or, to compare, a
//! heightfield). A terrain rapier refuses is an error, never a stand-in plane.

use super::{v3, PlaceError};
use crate::terrain::Terrain;
use rapier3d::prelude::*;

/// The terrain as a collider. A triangle mesh in world coordinates whose pseudo-normals
/// (`FIX_INTERNAL_EDGES`, so spheres do not catch on internal edges) are computed once when
/// it is built; a heightfield computes them at every contact query, which made it the most
/// expensive part of a step. Set `TRACKSIGHT_HEIGHTFIELD=1` to compare.
pub(super) fn collider(terrain: &Terrain) -> Result<ColliderBuilder, PlaceError> {
    let (nx, ny) = (terrain.nx, terrain.ny);
    if std::env::var_os("TRACKSIGHT_HEIGHTFIELD").is_some() {
        // parry's heightfield is y-up with rows along z and columns along x, centred on its
        // origin. Turning it +90° about x maps local (x, h, z) to world (x, -z, h), so row 0
        // (local z = -size/2) is the largest world y.
        let mut data = vec![0.0f32; nx * ny];
        for ix in 0..nx {
            for iz in 0..ny {
                data[iz + ix * ny] = terrain.sample(ix, ny - 1 - iz) as f32;
            }
        }
        let c = terrain.center();
        return Ok(ColliderBuilder::heightfield_with_flags(
            Array2::new(ny, nx, data),
            v3(terrain.size_x(), 1.0, terrain.size_y()),
            HeightFieldFlags::FIX_INTERNAL_EDGES,
        )
        .translation(v3(c[0], c[1], 0.0))
        .rotation(v3(std::f64::consts::FRAC_PI_2, 0.0, 0.0))
        .friction(terrain.default_friction as f32));
    }
    let mut vertices = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let x = terrain.origin[0] + i as f64 * terrain.resolution;
            let y = terrain.origin[1] + j as f64 * terrain.resolution;
            vertices.push(v3(x, y, terrain.sample(i, j)));
        }
    }
    let mut indices = Vec::with_capacity(2 * (nx - 1) * (ny - 1));
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u32;
            let (b, c, d) = (a + 1, a + nx as u32 + 1, a + nx as u32);
            // Counter-clockwise seen from above: normals point up.
            indices.push([a, b, c]);
            indices.push([a, c, d]);
        }
    }
    // A checked terrain is a regular grid of finite heights, which makes a valid mesh; a
    // terrain that does not is an error, never a flat plane the predictor would call safe.
    ColliderBuilder::trimesh_with_flags(
        vertices,
        indices,
        TriMeshFlags::FIX_INTERNAL_EDGES | TriMeshFlags::ORIENTED,
    )
    .map(|b| b.friction(terrain.default_friction as f32))
    .map_err(|e| PlaceError::Ground(e.to_string()))
}
