//! A transform buffer as ROS's tf2 keeps one: frames in a tree (REP 105: `map -> odom ->
//! base_link -> camera...`), each edge a parent-to-child transform, fixed (`/tf_static`)
//! or a short history of stamped ones (`/tf`), looked up between any two frames of the tree
//! at a stamp.
//!
//! - A transform `parent -> child` maps points in `child` into `parent` (tf2's convention:
//!   `translation` is where the child's origin sits in the parent).
//! - A lookup at a stamp interpolates each moving edge between the samples around it
//!   (translation linearly, rotation by slerp) and refuses a stamp outside what the edge
//!   knows by more than [`TfBuffer::tolerance_s`], as tf2 refuses to extrapolate: a cloud
//!   placed with a guessed transform is worse than a cloud not placed.
//! - Frame names are compared without a leading `/` (ROS 1 names may carry one).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use std::collections::{HashMap, VecDeque};

/// Why a lookup failed, in words a ROS user acts on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TfError {
    /// No chain of transforms joins the two frames.
    #[error("no transform from {from} to {to}")]
    NoPath { from: String, to: String },
    /// A moving edge on the way is not known at the stamp.
    #[error(
        "the transform {parent} -> {child} is known from {first:.3} s to {last:.3} s, not at {t:.3} s"
    )]
    OutOfRange {
        parent: String,
        child: String,
        t: f64,
        first: f64,
        last: f64,
    },
}

/// One edge of the tree: the child's parent and how the child sits in it.
#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    /// A `/tf_static` edge: the same at every stamp.
    fixed: bool,
    /// Stamped transforms, oldest first (one, for a fixed edge).
    history: VecDeque<(f64, Isometry3<f64>)>,
}

/// The buffer: every child frame's edge to its parent.
#[derive(Debug, Clone)]
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
    /// How much history a moving edge keeps (s). Default 10, as tf2's buffer.
    pub cache_s: f64,
    /// How far past either end of an edge's history a stamp may be and still take the
    /// nearest sample (s). Default 0.1: a cloud stamped a little after the latest `/tf`
    /// (which comes at 10 to 50 Hz) is placed; one from a second ago with no `/tf` since is
    /// refused.
    pub tolerance_s: f64,
}

impl Default for TfBuffer {
    fn default() -> Self {
        Self {
            edges: HashMap::new(),
            cache_s: 10.0,
            tolerance_s: 0.1,
        }
    }
}

/// A frame's name as compared: without a leading `/`.
pub fn frame_name(name: &str) -> &str {
    name.trim_start_matches('/')
}

impl TfBuffer {
    /// Adds the transform `parent -> child` at stamp `t` (a `/tf_static` one when `fixed`).
    /// A child given a new parent forgets the old edge, as tf2 does.
    pub fn set(&mut self, parent: &str, child: &str, t: f64, iso: Isometry3<f64>, fixed: bool) {
        let (parent, child) = (frame_name(parent), frame_name(child));
        if parent.is_empty() || child.is_empty() || parent == child || !t.is_finite() {
            return;
        }
        let edge = self.edges.entry(child.to_string()).or_insert_with(|| Edge {
            parent: parent.to_string(),
            fixed,
            history: VecDeque::new(),
        });
        if edge.parent != parent || edge.fixed != fixed {
            edge.parent = parent.to_string();
            edge.fixed = fixed;
            edge.history.clear();
        }
        if fixed {
            edge.history.clear();
            edge.history.push_back((t, iso));
            return;
        }
        // Mostly in order; a late one goes where it belongs, a repeat replaces.
        let at = edge.history.partition_point(|(s, _)| *s < t);
        if edge.history.get(at).is_some_and(|(s, _)| *s == t) {
            edge.history[at].1 = iso;
        } else {
            edge.history.insert(at, (t, iso));
        }
        let newest = edge.history.back().map_or(t, |(s, _)| *s);
        while edge
            .history
            .front()
            .is_some_and(|(s, _)| *s < newest - self.cache_s)
            && edge.history.len() > 1
        {
            edge.history.pop_front();
        }
    }

    /// Whether `frame` is in the tree (as a parent or a child).
    pub fn knows(&self, frame: &str) -> bool {
        let f = frame_name(frame);
        self.edges.contains_key(f) || self.edges.values().any(|e| e.parent == f)
    }

    /// The frames from `frame` up to its root, `frame` first.
    fn chain(&self, frame: &str) -> Vec<String> {
        let mut out = vec![frame.to_string()];
        while let Some(e) = self.edges.get(out.last().map_or("", String::as_str)) {
            // A loop in what peers sent: stop rather than walk it for ever.
            if out.contains(&e.parent) || out.len() > 64 {
                break;
            }
            out.push(e.parent.clone());
        }
        out
    }

    /// The transform of `child` in its parent at `t` (`None`: the latest).
    fn edge_at(&self, child: &str, t: Option<f64>) -> Result<Isometry3<f64>, TfError> {
        let e = &self.edges[child];
        let (Some(&(first, a)), Some(&(last, b))) = (e.history.front(), e.history.back()) else {
            return Err(TfError::NoPath {
                from: child.to_string(),
                to: e.parent.clone(),
            });
        };
        let Some(t) = t.filter(|_| !e.fixed) else {
            return Ok(b);
        };
        if t < first - self.tolerance_s || t > last + self.tolerance_s {
            return Err(TfError::OutOfRange {
                parent: e.parent.clone(),
                child: child.to_string(),
                t,
                first,
                last,
            });
        }
        if t <= first {
            return Ok(a);
        }
        if t >= last {
            return Ok(b);
        }
        let k = e.history.partition_point(|(s, _)| *s <= t);
        let ((t0, p), (t1, q)) = (e.history[k - 1], e.history[k]);
        let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        Ok(interpolate(&p, &q, f))
    }

    /// The transform from `source` into `target` at stamp `t` (`None`: each edge's
    /// latest): it maps a point given in `source` to the same point in `target`, as tf2's
    /// `lookupTransform(target, source, t)`.
    pub fn lookup(
        &self,
        target: &str,
        source: &str,
        t: Option<f64>,
    ) -> Result<Isometry3<f64>, TfError> {
        let (target, source) = (frame_name(target), frame_name(source));
        if target == source {
            return Ok(Isometry3::identity());
        }
        let up_s = self.chain(source);
        let up_t = self.chain(target);
        let Some((i, j)) = up_s
            .iter()
            .enumerate()
            .find_map(|(i, f)| up_t.iter().position(|g| g == f).map(|j| (i, j)))
        else {
            return Err(TfError::NoPath {
                from: source.to_string(),
                to: target.to_string(),
            });
        };
        // Each side in the common ancestor: the product of its edges up to it.
        let to_common = |chain: &[String]| -> Result<Isometry3<f64>, TfError> {
            let mut iso = Isometry3::identity();
            for f in chain.iter().rev() {
                iso *= self.edge_at(f, t)?;
            }
            Ok(iso)
        };
        let source_in_common = to_common(&up_s[..i])?;
        let target_in_common = to_common(&up_t[..j])?;
        Ok(target_in_common.inverse() * source_in_common)
    }

    /// The newest stamp at which `source` can be looked up in `target` (every moving edge
    /// between them known), or `None` when they are not joined. Fixed edges count as
    /// always known; a chain of fixed edges only gives `Some(f64::INFINITY)`.
    pub fn latest(&self, target: &str, source: &str) -> Option<f64> {
        let (target, source) = (frame_name(target), frame_name(source));
        self.lookup(target, source, None).ok()?;
        let up_s = self.chain(source);
        let up_t = self.chain(target);
        let (i, j) = up_s
            .iter()
            .enumerate()
            .find_map(|(i, f)| up_t.iter().position(|g| g == f).map(|j| (i, j)))?;
        up_s[..i]
            .iter()
            .chain(&up_t[..j])
            .map(|f| &self.edges[f])
            .filter(|e| !e.fixed)
            .filter_map(|e| e.history.back().map(|(s, _)| *s))
            .reduce(f64::min)
            .or(Some(f64::INFINITY))
    }

    /// `points` given in `source`, in `target` at stamp `t`.
    pub fn transform_points(
        &self,
        target: &str,
        source: &str,
        t: Option<f64>,
        points: &[[f32; 3]],
    ) -> Result<Vec<[f32; 3]>, TfError> {
        let iso = self.lookup(target, source, t)?;
        Ok(points
            .iter()
            .map(|p| {
                let q = iso * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect())
    }
}

/// A share `f` of the way from `a` to `b`: translation linearly, rotation by slerp.
fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, f: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, f);
    let r = a
        .rotation
        .try_slerp(&b.rotation, f, 1e-9)
        .unwrap_or(if f < 0.5 { a.rotation } else { b.rotation });
    Isometry3::from_parts(Translation3::from(t), r)
}

/// A transform from a translation and a unit quaternion as ROS sends them (x, y, z, w);
/// `None` when the quaternion is not finite or has no length.
pub fn isometry(translation: [f64; 3], quaternion: [f64; 4]) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = quaternion;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(n.is_finite() && n > 1e-9) || translation.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[cfg(test)]
mod tests;
