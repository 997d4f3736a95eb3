//! g2o pose graphs of 3-D poses, as g2o's `types_slam3d` reads them (and GTSAM's `readG2o`):
//! `VERTEX_SE3:QUAT id x y z qx qy qz qw` per pose and
//! `EDGE_SE3:QUAT from to x y z qx qy qz qw` followed by the 21 entries on and above the
//! diagonal of the information matrix, row by row, per relative measurement. Lines starting
//! with `#` are comments. Numbers are the shortest that read back exactly.

use crate::geometry::matrix::{upper_triangle, Mat6};
use crate::geometry::Pose;
use crate::io::trajectory::fmt_f64;

/// A relative-pose measurement between two vertices: `measurement` is the pose of `to` in the
/// frame of `from`; `information` is over g2o's error (translation, quaternion x y z).
pub struct Edge {
    pub from: usize,
    pub to: usize,
    pub measurement: Pose,
    pub information: Mat6,
}

fn pose_fields(p: &Pose) -> [f64; 7] {
    let q = p.quaternion();
    [p.t.x, p.t.y, p.t.z, q.x, q.y, q.z, q.w]
}

fn line(tag: &str, ids: &[usize], values: &[f64]) -> String {
    let mut fields: Vec<String> = vec![tag.to_string()];
    fields.extend(ids.iter().map(|i| i.to_string()));
    fields.extend(values.iter().map(|v| fmt_f64(*v)));
    fields.join(" ") + "\n"
}

/// The file: `header` lines as comments, vertex i = `poses[i]`, the edges, and `FIX 0` (the
/// first pose anchors the graph).
pub fn pose_graph_string(header: &[String], poses: &[Pose], edges: &[Edge]) -> String {
    let mut out: String = header.iter().map(|h| format!("# {h}\n")).collect();
    for (i, p) in poses.iter().enumerate() {
        out.push_str(&line("VERTEX_SE3:QUAT", &[i], &pose_fields(p)));
    }
    for e in edges {
        let values: Vec<f64> = pose_fields(&e.measurement)
            .into_iter()
            .chain(upper_triangle(&e.information))
            .collect();
        out.push_str(&line("EDGE_SE3:QUAT", &[e.from, e.to], &values));
    }
    if !poses.is_empty() {
        out.push_str("FIX 0\n");
    }
    out
}
