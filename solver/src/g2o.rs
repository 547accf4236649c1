//! Reader for g2o pose graphs (`VERTEX_SE2` / `EDGE_SE2`, `VERTEX_SE3:QUAT` / `EDGE_SE3:QUAT`,
//! `FIX`), and their conversion to a [`FactorGraph`] with the conventions of GTSAM's `readG2o`
//! so that costs are comparable with GTSAM's:
//!
//! - `VERTEX_SE2 id x y theta`; `EDGE_SE2 i j x y theta I11 I12 I13 I22 I23 I33`: the
//!   information matrix is given as its upper triangle, row by row, in the order `(x, y, theta)`,
//!   which is also the order of the [`SE2`] tangent and of GTSAM's `Pose2` chart.
//! - `VERTEX_SE3:QUAT id x y z qx qy qz qw`; `EDGE_SE3:QUAT i j x y z qx qy qz qw` followed by
//!   the 21 upper-triangular entries of the 6x6 information in g2o's order
//!   `(translation, rotation)`. It is permuted to `(rotation, translation)`, the order of the
//!   [`SE3`] tangent and of GTSAM's `Pose3` (`P^T I P`), and used unscaled with the residual
//!   `Log(T_ij_meas^-1 T_i^-1 T_j)` (GTSAM's `BetweenFactor<Pose3>`).
//! - `FIX id`: the vertex is held constant.
//!
//! Blank lines and lines starting with `#` are ignored; anything else malformed (unknown tag,
//! wrong token count, a token that is not a finite number, a zero quaternion, a duplicate vertex,
//! an edge to an unknown vertex, an information matrix that is not positive definite, 2D and 3D
//! mixed) is a [`SolverError::Parse`] naming file and line.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{DMatrix, Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3};

use crate::error::{SolverError, read_text_file};
use crate::factor::BetweenFactor;
use crate::graph::FactorGraph;
use crate::key::Key;
use crate::manifold::{SE2, SE3};
use crate::noise::NoiseModel;
use crate::values::Values;

/// A 2D edge.
#[derive(Clone, Debug)]
pub struct Edge2 {
    /// From vertex.
    pub from: u64,
    /// To vertex.
    pub to: u64,
    /// Measured `T_from^-1 T_to`.
    pub measurement: SE2,
    /// Information in `(x, y, theta)` order.
    pub information: Matrix3<f64>,
}

/// A 3D edge.
#[derive(Clone, Debug)]
pub struct Edge3 {
    /// From vertex.
    pub from: u64,
    /// To vertex.
    pub to: u64,
    /// Measured `T_from^-1 T_to`.
    pub measurement: SE3,
    /// Information in `(rotation, translation)` order (already permuted from g2o's).
    pub information: Matrix6<f64>,
}

/// A parsed g2o file. Vertices and edges keep file order.
#[derive(Clone, Debug, Default)]
pub struct G2oGraph {
    /// 2D vertices.
    pub poses2: Vec<(u64, SE2)>,
    /// 3D vertices.
    pub poses3: Vec<(u64, SE3)>,
    /// 2D edges.
    pub edges2: Vec<Edge2>,
    /// 3D edges.
    pub edges3: Vec<Edge3>,
    /// Vertices named by `FIX` lines.
    pub fixed: Vec<u64>,
}

/// Key of 2D vertex `id`.
pub fn key2(id: u64) -> Key<SE2> {
    Key::new('x', id)
}

/// Key of 3D vertex `id`.
pub fn key3(id: u64) -> Key<SE3> {
    Key::new('x', id)
}

struct Line<'a> {
    file: &'a str,
    line: usize,
}

impl Line<'_> {
    fn err(&self, msg: impl Into<String>) -> SolverError {
        SolverError::Parse {
            file: self.file.to_string(),
            line: self.line,
            msg: msg.into(),
        }
    }
    fn numbers(&self, toks: &[&str], expect: usize, tag: &str) -> Result<Vec<f64>, SolverError> {
        if toks.len() != expect {
            return Err(self.err(format!(
                "{tag} needs {expect} values after the tag, found {}",
                toks.len()
            )));
        }
        toks.iter()
            .map(|t| match t.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(self.err(format!("{tag}: '{t}' is not a finite number"))),
            })
            .collect()
    }
    fn id(&self, t: &str, tag: &str) -> Result<u64, SolverError> {
        t.parse::<u64>()
            .map_err(|_| self.err(format!("{tag}: '{t}' is not a vertex id")))
    }
}

fn quat(l: &Line, v: &[f64]) -> Result<UnitQuaternion<f64>, SolverError> {
    let q = Quaternion::new(v[3], v[0], v[1], v[2]);
    if q.norm() < 1e-12 {
        return Err(l.err("zero quaternion"));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

fn upper<const N: usize>(v: &[f64]) -> nalgebra::SMatrix<f64, N, N> {
    let mut m = nalgebra::SMatrix::<f64, N, N>::zeros();
    let mut k = 0;
    for i in 0..N {
        for j in i..N {
            m[(i, j)] = v[k];
            m[(j, i)] = v[k];
            k += 1;
        }
    }
    m
}

fn is_pd(m: &DMatrix<f64>) -> bool {
    nalgebra::linalg::Cholesky::new(m.clone()).is_some()
}

/// Parse g2o text; `file` names the source in errors.
pub fn parse_g2o(text: &str, file: &str) -> Result<G2oGraph, SolverError> {
    let mut g = G2oGraph::default();
    let mut seen: HashMap<u64, usize> = HashMap::new();
    let mut pending: Vec<(u64, u64, usize)> = Vec::new();
    let mut fixed_lines = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let l = Line { file, line: i + 1 };
        let toks: Vec<&str> = raw.split_whitespace().collect();
        let Some(&tag) = toks.first() else { continue };
        if tag.starts_with('#') {
            continue;
        }
        let rest = &toks[1..];
        match tag {
            "VERTEX_SE2" | "VERTEX_SE3:QUAT" => {
                let n = if tag == "VERTEX_SE2" { 3 } else { 7 };
                if rest.len() != n + 1 {
                    return Err(l.err(format!(
                        "{tag} needs an id and {n} values, found {} tokens",
                        rest.len()
                    )));
                }
                let id = l.id(rest[0], tag)?;
                let v = l.numbers(&rest[1..], n, tag)?;
                if let Some(prev) = seen.insert(id, l.line) {
                    return Err(l.err(format!("vertex {id} already defined on line {prev}")));
                }
                if tag == "VERTEX_SE2" {
                    g.poses2.push((id, SE2::new(v[0], v[1], v[2])));
                } else {
                    let q = quat(&l, &v[3..7])?;
                    g.poses3.push((
                        id,
                        SE3::new(
                            q.to_rotation_matrix().into_inner(),
                            Vector3::new(v[0], v[1], v[2]),
                        ),
                    ));
                }
            }
            "EDGE_SE2" | "EDGE_SE3:QUAT" => {
                let (n, ni) = if tag == "EDGE_SE2" { (3, 6) } else { (7, 21) };
                if rest.len() != 2 + n + ni {
                    return Err(l.err(format!(
                        "{tag} needs 2 ids, {n} measurement values and {ni} information \
                         entries, found {} tokens",
                        rest.len()
                    )));
                }
                let (a, b) = (l.id(rest[0], tag)?, l.id(rest[1], tag)?);
                if a == b {
                    return Err(l.err(format!("{tag} connects vertex {a} to itself")));
                }
                let v = l.numbers(&rest[2..], n + ni, tag)?;
                if tag == "EDGE_SE2" {
                    let info = upper::<3>(&v[3..]);
                    if !is_pd(&DMatrix::from_column_slice(3, 3, info.as_slice())) {
                        return Err(l.err("information matrix is not positive definite"));
                    }
                    g.edges2.push(Edge2 {
                        from: a,
                        to: b,
                        measurement: SE2::new(v[0], v[1], v[2]),
                        information: info,
                    });
                } else {
                    let q = quat(&l, &v[3..7])?;
                    let m = upper::<6>(&v[7..]);
                    // (t, r) -> (r, t)
                    let mut info = Matrix6::zeros();
                    for r in 0..6 {
                        for c in 0..6 {
                            info[(r, c)] = m[((r + 3) % 6, (c + 3) % 6)];
                        }
                    }
                    if !is_pd(&DMatrix::from_column_slice(6, 6, info.as_slice())) {
                        return Err(l.err("information matrix is not positive definite"));
                    }
                    g.edges3.push(Edge3 {
                        from: a,
                        to: b,
                        measurement: SE3::new(
                            q.to_rotation_matrix().into_inner(),
                            Vector3::new(v[0], v[1], v[2]),
                        ),
                        information: info,
                    });
                }
                pending.push((a, b, l.line));
            }
            "FIX" => {
                if rest.is_empty() {
                    return Err(l.err("FIX needs at least one vertex id"));
                }
                for t in rest {
                    let id = l.id(t, tag)?;
                    g.fixed.push(id);
                    fixed_lines.push((id, l.line));
                }
            }
            other => {
                return Err(l.err(format!("unsupported g2o tag '{other}'")));
            }
        }
        if !g.poses2.is_empty() && (!g.poses3.is_empty() || !g.edges3.is_empty())
            || !g.edges2.is_empty() && !g.poses3.is_empty()
        {
            return Err(l.err("2D and 3D elements mixed in one file"));
        }
    }
    for (a, b, line) in pending {
        for id in [a, b] {
            if !seen.contains_key(&id) {
                return Err(SolverError::Parse {
                    file: file.to_string(),
                    line,
                    msg: format!("edge refers to vertex {id}, which is never defined"),
                });
            }
        }
    }
    for (id, line) in fixed_lines {
        if !seen.contains_key(&id) {
            return Err(SolverError::Parse {
                file: file.to_string(),
                line,
                msg: format!("FIX refers to vertex {id}, which is never defined"),
            });
        }
    }
    if g.poses2.is_empty() && g.poses3.is_empty() {
        return Err(SolverError::Parse {
            file: file.to_string(),
            line: 0,
            msg: "no vertices".into(),
        });
    }
    Ok(g)
}

/// Read and parse a g2o file.
pub fn read_g2o(path: impl AsRef<Path>) -> Result<G2oGraph, SolverError> {
    let (text, name) = read_text_file(path.as_ref())?;
    parse_g2o(&text, &name)
}

impl G2oGraph {
    /// Whether the graph is 3D.
    pub fn is_3d(&self) -> bool {
        !self.poses3.is_empty()
    }

    /// Number of vertices.
    pub fn num_vertices(&self) -> usize {
        self.poses2.len() + self.poses3.len()
    }

    /// Number of edges.
    pub fn num_edges(&self) -> usize {
        self.edges2.len() + self.edges3.len()
    }

    /// Between factors with full information noise models, the vertices as initial values
    /// (keys [`key2`] / [`key3`]), the first vertex of the file and every `FIX`ed vertex held
    /// constant (gauge).
    pub fn to_problem(&self) -> Result<(FactorGraph, Values), SolverError> {
        let mut graph = FactorGraph::new();
        let mut values = Values::new();
        for (id, p) in &self.poses2 {
            values.insert(key2(*id), *p);
        }
        for (id, p) in &self.poses3 {
            values.insert(key3(*id), *p);
        }
        for e in &self.edges2 {
            let info = DMatrix::from_column_slice(3, 3, e.information.as_slice());
            graph.add(
                BetweenFactor::new(key2(e.from), key2(e.to), e.measurement),
                NoiseModel::information(info)?,
            );
        }
        for e in &self.edges3 {
            let info = DMatrix::from_column_slice(6, 6, e.information.as_slice());
            graph.add(
                BetweenFactor::new(key3(e.from), key3(e.to), e.measurement),
                NoiseModel::information(info)?,
            );
        }
        let first = self
            .poses2
            .first()
            .map(|p| p.0)
            .or(self.poses3.first().map(|p| p.0));
        for id in first.into_iter().chain(self.fixed.iter().copied()) {
            graph.hold_constant(crate::key::KeyId::new('x', id));
        }
        Ok((graph, values))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_line(text: &str) -> (usize, String) {
        match parse_g2o(text, "test.g2o") {
            Err(SolverError::Parse { file, line, msg }) => {
                assert_eq!(file, "test.g2o");
                let shown = SolverError::Parse {
                    file: file.clone(),
                    line,
                    msg: msg.clone(),
                }
                .to_string();
                assert!(shown.starts_with(&format!("test.g2o:{line}:")), "{shown}");
                (line, msg)
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    const GOOD2: &str = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.1\n\
        EDGE_SE2 0 1 1 0 0.1 10 0 0 10 0 20\n";

    #[test]
    fn parses_2d_and_3d() {
        let g = parse_g2o(GOOD2, "a").unwrap();
        assert_eq!((g.poses2.len(), g.edges2.len()), (2, 1));
        assert_eq!(g.edges2[0].information[(2, 2)], 20.0);
        let t = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 2 3 0 0 0.7071068 0.7071068\n\
                 EDGE_SE3:QUAT 0 1 1 2 3 0 0 0 1 1 0 0 0 0 0 2 0 0 0 0 3 0 0 0 4 0 0 5 0 6\nFIX 1\n";
        let g = parse_g2o(t, "b").unwrap();
        let info = g.edges3[0].information;
        // rotation block first
        assert_eq!(
            (info[(0, 0)], info[(2, 2)], info[(3, 3)], info[(5, 5)]),
            (4.0, 6.0, 1.0, 3.0)
        );
        assert_eq!(g.fixed, vec![1]);
        let (graph, values) = g.to_problem().unwrap();
        assert_eq!(graph.len(), 1);
        assert_eq!(values.len(), 2);
        assert!(graph.is_constant(key3(0).id()) && graph.is_constant(key3(1).id()));
    }

    #[test]
    fn malformed_files_name_the_line() {
        assert_eq!(err_line("VERTEX_SE2 0 0 0\n").0, 1);
        assert_eq!(err_line("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 x 0\n").0, 2);
        assert_eq!(err_line("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 0 0 0\n").0, 2);
        assert_eq!(
            err_line("VERTEX_SE2 0 0 0 0\n\nVERTEX_SE2 1 0 nan 0\n").0,
            3
        );
        assert_eq!(
            err_line("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n").0,
            2
        );
        assert_eq!(
            err_line("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n").0,
            3
        );
        assert_eq!(
            err_line("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0\n").0,
            3
        );
        assert_eq!(err_line("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n").0, 1);
        assert_eq!(err_line("VERTEX_SE2 0 0 0 0\nVERTEX_XY 1 0 0\n").0, 2);
        assert_eq!(
            err_line("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n").0,
            2
        );
        assert_eq!(err_line("VERTEX_SE2 0 0 0 0\nFIX 3\n").0, 2);
        assert_eq!(err_line("# nothing\n").0, 0);
        match read_g2o("/nonexistent/file.g2o") {
            Err(SolverError::Io { file, .. }) => assert!(file.contains("nonexistent")),
            other => panic!("{other:?}"),
        }
    }
}
