//! NIST StRD nonlinear regression problems: reader, the 27 model functions with analytic
//! derivatives, a solve through the factor-graph engine, and the log relative error (LRE).
//!
//! A problem is `min_b 0.5 sum_i (f(x_i; b) - y_i)^2` (Nelson fits `log y`). The parameters
//! form one [`VectorN`] variable and the residuals one [`Factor`] whose Jacobian rows are the
//! analytic gradients `df/db` of the model.
//!
//! The accuracy of an estimate `x` of a certified value `c` is the log relative error
//! `LRE = -log10(|x - c| / |c|)` (number of correct significant digits), clamped to
//! `[0, 15]`.

use std::f64::consts::PI;
use std::path::Path;

use nalgebra::{DMatrix, DVector};

use crate::error::{SolverError, read_text_file};
use crate::factor::{Factor, Linearization, value};
use crate::graph::FactorGraph;
use crate::key::{Key, KeyId};
use crate::manifold::VectorN;
use crate::noise::NoiseModel;
use crate::optimizer::{SolverOptions, Summary, optimize};
use crate::values::Values;

/// The model functions of the StRD nonlinear problems (named by dataset).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Model {
    Bennett5,
    BoxBod,
    Chwirut,
    DanWood,
    Enso,
    Eckerle4,
    Gauss,
    Rational33,
    Kirby2,
    Lanczos,
    Mgh09,
    Mgh10,
    Mgh17,
    Misra1a,
    Misra1b,
    Misra1c,
    Misra1d,
    Nelson,
    Rat42,
    Rat43,
    Roszman1,
}

impl Model {
    /// The model of a dataset name (e.g. `"Misra1a"`).
    pub fn from_name(name: &str) -> Option<Model> {
        use Model::*;
        Some(match name.to_ascii_lowercase().as_str() {
            "bennett5" => Bennett5,
            "boxbod" => BoxBod,
            "chwirut1" | "chwirut2" => Chwirut,
            "danwood" => DanWood,
            "enso" => Enso,
            "eckerle4" => Eckerle4,
            "gauss1" | "gauss2" | "gauss3" => Gauss,
            "hahn1" | "thurber" => Rational33,
            "kirby2" => Kirby2,
            "lanczos1" | "lanczos2" | "lanczos3" => Lanczos,
            "mgh09" => Mgh09,
            "mgh10" => Mgh10,
            "mgh17" => Mgh17,
            "misra1a" => Misra1a,
            "misra1b" => Misra1b,
            "misra1c" => Misra1c,
            "misra1d" => Misra1d,
            "nelson" => Nelson,
            "rat42" => Rat42,
            "rat43" => Rat43,
            "roszman1" => Roszman1,
            _ => return None,
        })
    }

    /// Number of parameters.
    pub fn num_params(self) -> usize {
        use Model::*;
        match self {
            BoxBod | DanWood | Misra1a | Misra1b | Misra1c | Misra1d => 2,
            Bennett5 | Chwirut | Eckerle4 | Mgh10 | Nelson | Rat42 => 3,
            Mgh09 | Rat43 | Roszman1 => 4,
            Kirby2 | Mgh17 => 5,
            Lanczos => 6,
            Rational33 => 7,
            Gauss => 8,
            Enso => 9,
        }
    }

    /// Number of predictor variables (2 for Nelson, else 1).
    pub fn num_predictors(self) -> usize {
        if self == Model::Nelson { 2 } else { 1 }
    }

    /// `f(x; b)`, writing `df/db` into `grad` (length [`Model::num_params`]).
    pub fn eval(self, x: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        use Model::*;
        let x0 = x[0];
        match self {
            Misra1a | BoxBod => {
                // b1 (1 - exp(-b2 x))
                let e = (-b[1] * x0).exp();
                grad[0] = 1.0 - e;
                grad[1] = b[0] * x0 * e;
                b[0] * (1.0 - e)
            }
            Chwirut => {
                // exp(-b1 x) / (b2 + b3 x)
                let e = (-b[0] * x0).exp();
                let d = b[1] + b[2] * x0;
                grad[0] = -x0 * e / d;
                grad[1] = -e / (d * d);
                grad[2] = -x0 * e / (d * d);
                e / d
            }
            DanWood => {
                // b1 x^b2
                let p = x0.powf(b[1]);
                grad[0] = p;
                grad[1] = b[0] * p * x0.ln();
                b[0] * p
            }
            Bennett5 => {
                // b1 (b2 + x)^(-1/b3)
                let u = b[1] + x0;
                let p = u.powf(-1.0 / b[2]);
                grad[0] = p;
                grad[1] = -b[0] * p / (b[2] * u);
                grad[2] = b[0] * p * u.ln() / (b[2] * b[2]);
                b[0] * p
            }
            Enso => {
                let a = 2.0 * PI * x0 / 12.0;
                let w4 = 2.0 * PI * x0 / b[3];
                let w7 = 2.0 * PI * x0 / b[6];
                let (s4, c4) = w4.sin_cos();
                let (s7, c7) = w7.sin_cos();
                grad[0] = 1.0;
                grad[1] = a.cos();
                grad[2] = a.sin();
                grad[3] = (-b[4] * s4 + b[5] * c4) * (-w4 / b[3]);
                grad[4] = c4;
                grad[5] = s4;
                grad[6] = (-b[7] * s7 + b[8] * c7) * (-w7 / b[6]);
                grad[7] = c7;
                grad[8] = s7;
                b[0] + b[1] * a.cos()
                    + b[2] * a.sin()
                    + b[4] * c4
                    + b[5] * s4
                    + b[7] * c7
                    + b[8] * s7
            }
            Eckerle4 => {
                // (b1/b2) exp(-0.5 ((x - b3)/b2)^2)
                let z = (x0 - b[2]) / b[1];
                let e = (-0.5 * z * z).exp();
                grad[0] = e / b[1];
                grad[1] = b[0] * e * (z * z - 1.0) / (b[1] * b[1]);
                grad[2] = b[0] / b[1] * e * z / b[1];
                b[0] / b[1] * e
            }
            Gauss => {
                // b1 exp(-b2 x) + b3 exp(-(x-b4)^2/b5^2) + b6 exp(-(x-b7)^2/b8^2)
                let e1 = (-b[1] * x0).exp();
                grad[0] = e1;
                grad[1] = -b[0] * x0 * e1;
                let mut f = b[0] * e1;
                for k in [2usize, 5] {
                    let (a, m, s) = (b[k], b[k + 1], b[k + 2]);
                    let d = x0 - m;
                    let e = (-(d * d) / (s * s)).exp();
                    grad[k] = e;
                    grad[k + 1] = a * e * 2.0 * d / (s * s);
                    grad[k + 2] = a * e * 2.0 * d * d / (s * s * s);
                    f += a * e;
                }
                f
            }
            // (b1 + b2 x + b3 x^2 + b4 x^3) / (1 + b5 x + b6 x^2 + b7 x^3)
            Rational33 => rational(3, b, x0, grad),
            // (b1 + b2 x + b3 x^2) / (1 + b4 x + b5 x^2)
            Kirby2 => rational(2, b, x0, grad),
            Lanczos => {
                // sum_k b_{2k-1} exp(-b_{2k} x)
                let mut f = 0.0;
                for k in 0..3 {
                    let e = (-b[2 * k + 1] * x0).exp();
                    grad[2 * k] = e;
                    grad[2 * k + 1] = -b[2 * k] * x0 * e;
                    f += b[2 * k] * e;
                }
                f
            }
            Mgh09 => {
                // b1 (x^2 + x b2) / (x^2 + x b3 + b4)
                let n = x0 * x0 + x0 * b[1];
                let d = x0 * x0 + x0 * b[2] + b[3];
                grad[0] = n / d;
                grad[1] = b[0] * x0 / d;
                grad[2] = -b[0] * n * x0 / (d * d);
                grad[3] = -b[0] * n / (d * d);
                b[0] * n / d
            }
            Mgh10 => {
                // b1 exp(b2 / (x + b3))
                let u = x0 + b[2];
                let e = (b[1] / u).exp();
                grad[0] = e;
                grad[1] = b[0] * e / u;
                grad[2] = -b[0] * e * b[1] / (u * u);
                b[0] * e
            }
            Mgh17 => {
                // b1 + b2 exp(-x b4) + b3 exp(-x b5)
                let e4 = (-x0 * b[3]).exp();
                let e5 = (-x0 * b[4]).exp();
                grad[0] = 1.0;
                grad[1] = e4;
                grad[2] = e5;
                grad[3] = -b[1] * x0 * e4;
                grad[4] = -b[2] * x0 * e5;
                b[0] + b[1] * e4 + b[2] * e5
            }
            Misra1b => {
                // b1 (1 - (1 + b2 x / 2)^-2)
                let u = 1.0 + b[1] * x0 / 2.0;
                grad[0] = 1.0 - u.powi(-2);
                grad[1] = b[0] * x0 * u.powi(-3);
                b[0] * (1.0 - u.powi(-2))
            }
            Misra1c => {
                // b1 (1 - (1 + 2 b2 x)^-1/2)
                let u = 1.0 + 2.0 * b[1] * x0;
                grad[0] = 1.0 - u.powf(-0.5);
                grad[1] = b[0] * x0 * u.powf(-1.5);
                b[0] * (1.0 - u.powf(-0.5))
            }
            Misra1d => {
                // b1 b2 x / (1 + b2 x)
                let u = 1.0 + b[1] * x0;
                grad[0] = b[1] * x0 / u;
                grad[1] = b[0] * x0 / (u * u);
                b[0] * b[1] * x0 / u
            }
            Nelson => {
                // log y = b1 - b2 x1 exp(-b3 x2)
                let e = (-b[2] * x[1]).exp();
                grad[0] = 1.0;
                grad[1] = -x0 * e;
                grad[2] = b[1] * x0 * x[1] * e;
                b[0] - b[1] * x0 * e
            }
            Rat42 => {
                // b1 / (1 + exp(b2 - b3 x))
                let e = (b[1] - b[2] * x0).exp();
                let u = 1.0 + e;
                grad[0] = 1.0 / u;
                grad[1] = -b[0] * e / (u * u);
                grad[2] = b[0] * x0 * e / (u * u);
                b[0] / u
            }
            Rat43 => {
                // b1 / (1 + exp(b2 - b3 x))^(1/b4)
                let e = (b[1] - b[2] * x0).exp();
                let u = 1.0 + e;
                let p = u.powf(-1.0 / b[3]);
                grad[0] = p;
                grad[1] = -b[0] * p * e / (b[3] * u);
                grad[2] = b[0] * p * e * x0 / (b[3] * u);
                grad[3] = b[0] * p * u.ln() / (b[3] * b[3]);
                b[0] * p
            }
            Roszman1 => {
                // b1 - b2 x - arctan(b3 / (x - b4)) / pi, with the arctan as atan2(b3, x - b4)
                let v = x0 - b[3];
                let w = b[2] / v;
                let s = 1.0 / (PI * (1.0 + w * w));
                grad[0] = 1.0;
                grad[1] = -x0;
                grad[2] = -s / v;
                grad[3] = -s * b[2] / (v * v);
                // atan2 picks the branch of the certified values (b3 > 0, x - b4 < 0).
                b[0] - b[1] * x0 - b[2].atan2(v) / PI
            }
        }
    }
}

/// A parsed StRD problem.
#[derive(Clone, Debug)]
pub struct NistProblem {
    /// Dataset name.
    pub name: String,
    /// Its model.
    pub model: Model,
    /// Starting values: `starts[0]` is Start 1, `starts[1]` Start 2.
    pub starts: [Vec<f64>; 2],
    /// Certified parameter values.
    pub certified: Vec<f64>,
    /// Certified residual sum of squares.
    pub certified_rss: f64,
    /// Observations: predictors (1 or 2) and response.
    pub x: Vec<[f64; 2]>,
    /// Responses (log-transformed for Nelson).
    pub y: Vec<f64>,
}

fn perr(file: &str, line: usize, msg: impl Into<String>) -> SolverError {
    SolverError::Parse {
        file: file.to_string(),
        line,
        msg: msg.into(),
    }
}

fn num(file: &str, line: usize, t: &str) -> Result<f64, SolverError> {
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(perr(file, line, format!("'{t}' is not a finite number"))),
    }
}

/// Parse StRD text; `file` names the source in errors (its stem is the fallback dataset name).
pub fn parse_nist(text: &str, file: &str) -> Result<NistProblem, SolverError> {
    let mut name = None;
    let mut params: Vec<(usize, [f64; 3])> = Vec::new();
    let mut rss = None;
    let mut data_start = None;
    let lines: Vec<&str> = text.lines().collect();
    for (i, l) in lines.iter().enumerate() {
        let ln = i + 1;
        let toks: Vec<&str> = l.split_whitespace().collect();
        if l.trim_start().starts_with("Dataset Name:") && toks.len() >= 3 {
            name = Some(toks[2].to_string());
        } else if toks.len() >= 2 && toks[0].starts_with('b') && toks[1] == "=" {
            let idx: usize = toks[0][1..]
                .parse()
                .map_err(|_| perr(file, ln, format!("bad parameter name '{}'", toks[0])))?;
            if toks.len() < 5 {
                return Err(perr(
                    file,
                    ln,
                    format!(
                        "parameter line needs start 1, start 2 and certified value, found {} values",
                        toks.len() - 2
                    ),
                ));
            }
            let v = [
                num(file, ln, toks[2])?,
                num(file, ln, toks[3])?,
                num(file, ln, toks[4])?,
            ];
            params.push((idx, v));
        } else if l.trim_start().starts_with("Residual Sum of Squares:") {
            let t = toks
                .last()
                .ok_or_else(|| perr(file, ln, "missing residual sum of squares"))?;
            rss = Some(num(file, ln, t)?);
        } else if toks.len() >= 2 && toks[0] == "Data:" && toks[1] == "y" {
            data_start = Some(i + 1);
        }
    }
    let stem = Path::new(file)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let name = name.unwrap_or(stem);
    let model = Model::from_name(&name)
        .ok_or_else(|| perr(file, 0, format!("unknown StRD dataset '{name}'")))?;
    let np = model.num_params();
    if params.len() != np || params.iter().enumerate().any(|(k, (idx, _))| *idx != k + 1) {
        return Err(perr(
            file,
            0,
            format!(
                "{name} needs parameters b1..b{np}, found {} parameter lines",
                params.len()
            ),
        ));
    }
    let certified_rss = rss.ok_or_else(|| perr(file, 0, "no 'Residual Sum of Squares' line"))?;
    let data_start = data_start.ok_or_else(|| perr(file, 0, "no 'Data: y x' section"))?;
    let npred = model.num_predictors();
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for (i, l) in lines.iter().enumerate().skip(data_start) {
        let ln = i + 1;
        let toks: Vec<&str> = l.split_whitespace().collect();
        if toks.is_empty() {
            continue;
        }
        if toks.len() != 1 + npred {
            return Err(perr(
                file,
                ln,
                format!("data row needs {} numbers, found {}", 1 + npred, toks.len()),
            ));
        }
        let yv = num(file, ln, toks[0])?;
        let mut xv = [0.0; 2];
        for k in 0..npred {
            xv[k] = num(file, ln, toks[1 + k])?;
        }
        if model == Model::Nelson {
            if yv <= 0.0 {
                return Err(perr(file, ln, "Nelson needs y > 0 (the model fits log y)"));
            }
            y.push(yv.ln());
        } else {
            y.push(yv);
        }
        x.push(xv);
    }
    if y.len() < np {
        return Err(perr(
            file,
            lines.len(),
            format!("only {} observations for {np} parameters", y.len()),
        ));
    }
    Ok(NistProblem {
        name,
        model,
        starts: [
            params.iter().map(|p| p.1[0]).collect(),
            params.iter().map(|p| p.1[1]).collect(),
        ],
        certified: params.iter().map(|p| p.1[2]).collect(),
        certified_rss,
        x,
        y,
    })
}

/// The rational model of degree `m` over `m`, `n / d` with
/// `n = b_1 + b_2 x + ... + b_{m+1} x^m`, `d = 1 + b_{m+2} x + ... + b_{2m+1} x^m` (Hahn1 and
/// Thurber: `m = 3`; Kirby2: `m = 2`), and its gradient: `d f / d b_{k+1} = x^k / d`
/// (`k = 0..=m`), `d f / d b_{m+1+k} = -n x^k / d^2` (`k = 1..=m`).
fn rational(m: usize, b: &[f64], x: f64, grad: &mut [f64]) -> f64 {
    let (mut n, mut d, mut p) = (b[0], 1.0, 1.0);
    for k in 1..=m {
        p *= x;
        n += b[k] * p;
        d += b[m + k] * p;
    }
    let mut p = 1.0;
    grad[0] = p / d;
    for k in 1..=m {
        p *= x;
        grad[k] = p / d;
        grad[m + k] = -n * p / (d * d);
    }
    n / d
}

/// Read and parse a StRD `.dat` file.
pub fn read_nist(path: impl AsRef<Path>) -> Result<NistProblem, SolverError> {
    let (text, name) = read_text_file(path.as_ref())?;
    parse_nist(&text, &name)
}

/// All residuals `f(x_i; b) - y_i` of a problem as one factor on the parameter vector.
pub struct NistFactor {
    keys: [KeyId; 1],
    model: Model,
    x: Vec<[f64; 2]>,
    y: Vec<f64>,
}

impl NistFactor {
    /// Factor of `problem` on the parameter key `key`.
    pub fn new(problem: &NistProblem, key: KeyId) -> Self {
        Self {
            keys: [key],
            model: problem.model,
            x: problem.x.clone(),
            y: problem.y.clone(),
        }
    }

    fn params<'v>(&self, values: &'v Values) -> &'v [f64] {
        macro_rules! get {
            ($($n:literal),*) => {
                match self.model.num_params() {
                    $($n => value::<VectorN<$n>>(values, self.keys[0]).as_slice(),)*
                    _ => unreachable!("StRD models have 2 to 9 parameters"),
                }
            };
        }
        get!(2, 3, 4, 5, 6, 7, 8, 9)
    }
}

impl Factor for NistFactor {
    fn keys(&self) -> &[KeyId] {
        &self.keys
    }
    fn dim(&self) -> usize {
        self.y.len()
    }
    fn linearize(&self, values: &Values) -> Linearization {
        let b = self.params(values);
        let np = b.len();
        let m = self.y.len();
        let mut r = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, np);
        let mut grad = vec![0.0; np];
        for i in 0..m {
            r[i] = self.model.eval(&self.x[i], b, &mut grad) - self.y[i];
            for k in 0..np {
                j[(i, k)] = grad[k];
            }
        }
        (r, vec![j])
    }
}

/// Result of one StRD solve.
#[derive(Clone, Debug)]
pub struct NistResult {
    /// Estimated parameters.
    pub params: Vec<f64>,
    /// LRE of each parameter.
    pub lre_params: Vec<f64>,
    /// Residual sum of squares at the estimate.
    pub rss: f64,
    /// LRE of the residual sum of squares.
    pub lre_rss: f64,
    /// Solver summary.
    pub summary: Summary,
}

/// `-log10(|x - c| / |c|)` clamped to `[0, 15]` (`|x - c|` when `c = 0`).
pub fn lre(x: f64, c: f64) -> f64 {
    if !x.is_finite() {
        return 0.0;
    }
    let err = if c == 0.0 {
        x.abs()
    } else {
        (x - c).abs() / c.abs()
    };
    if err == 0.0 {
        15.0
    } else {
        (-err.log10()).clamp(0.0, 15.0) + 0.0
    }
}

/// Options suited to StRD (tight tolerances; the problems are small).
pub fn nist_options() -> SolverOptions {
    SolverOptions {
        max_iterations: 1000,
        function_tolerance: 1e-16,
        gradient_tolerance: 1e-30,
        step_tolerance: 1e-30,
        linear_solver: crate::linear::LinearSolverKind::Dense,
        // Ceres' default radius: more damping early helps from the far starts (start 1).
        initial_trust_radius: 1e4,
        ..SolverOptions::default()
    }
}

fn solve_n<const N: usize>(
    p: &NistProblem,
    start: &[f64],
    options: &SolverOptions,
) -> Result<(Vec<f64>, Summary), SolverError> {
    let key = Key::<VectorN<N>>::new('b', 0);
    let mut values = Values::new();
    values.insert(key, VectorN::<N>::from_column_slice(start));
    let mut graph = FactorGraph::new();
    graph.add(NistFactor::new(p, key.id()), NoiseModel::unit(p.y.len()));
    let summary = optimize(&graph, &mut values, options)?;
    let b = values.get(key).expect("inserted above");
    Ok((b.as_slice().to_vec(), summary))
}

/// Solve from start 1 or 2 (`start` in {1, 2}).
pub fn solve_nist(
    p: &NistProblem,
    start: usize,
    options: &SolverOptions,
) -> Result<NistResult, SolverError> {
    let s = &p.starts[start.clamp(1, 2) - 1];
    let (params, summary) = match p.model.num_params() {
        2 => solve_n::<2>(p, s, options)?,
        3 => solve_n::<3>(p, s, options)?,
        4 => solve_n::<4>(p, s, options)?,
        5 => solve_n::<5>(p, s, options)?,
        6 => solve_n::<6>(p, s, options)?,
        7 => solve_n::<7>(p, s, options)?,
        8 => solve_n::<8>(p, s, options)?,
        9 => solve_n::<9>(p, s, options)?,
        _ => unreachable!("StRD models have 2 to 9 parameters"),
    };
    let rss = 2.0 * summary.final_cost;
    Ok(NistResult {
        lre_params: params
            .iter()
            .zip(&p.certified)
            .map(|(x, c)| lre(*x, *c))
            .collect(),
        lre_rss: lre(rss, p.certified_rss),
        rss,
        params,
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_gradients_match_finite_differences() {
        use Model::*;
        // Representative points near each model's certified region.
        let cases: Vec<(Model, Vec<f64>, [f64; 2])> = vec![
            (Bennett5, vec![-2500.0, 46.7, 0.93], [8.0, 0.0]),
            (BoxBod, vec![213.8, 0.547], [3.0, 0.0]),
            (Chwirut, vec![0.19, 0.0061, 0.0105], [2.0, 0.0]),
            (DanWood, vec![0.77, 3.86], [1.5, 0.0]),
            (
                Enso,
                vec![10.5, 3.07, 0.53, 44.3, -1.6, 0.53, 26.9, 0.21, 1.5],
                [7.0, 0.0],
            ),
            (Eckerle4, vec![1.55, 4.09, 451.5], [450.0, 0.0]),
            (
                Gauss,
                vec![98.8, 0.011, 100.5, 111.6, 23.3, 73.7, 147.8, 19.7],
                [120.0, 0.0],
            ),
            (
                Rational33,
                vec![1.08, -0.12, 0.0041, -1.4e-6, -5.8e-3, 2.4e-4, -1.2e-7],
                [100.0, 0.0],
            ),
            (
                Kirby2,
                vec![1.67, -0.0013, 2.3e-5, -1.5e-3, -1.4e-5],
                [30.0, 0.0],
            ),
            (
                Lanczos,
                vec![0.0951, 1.0, 0.8607, 3.0, 1.5576, 5.0],
                [0.5, 0.0],
            ),
            (Mgh09, vec![0.19, 0.19, 0.12, 0.14], [1.0, 0.0]),
            (Mgh10, vec![0.0056, 6181.3, 345.2], [60.0, 0.0]),
            (
                Mgh17,
                vec![0.375, 1.94, -1.46, 0.0129, 0.0221],
                [100.0, 0.0],
            ),
            (Misra1a, vec![238.9, 5.5e-4], [300.0, 0.0]),
            (Misra1b, vec![337.9, 3.9e-4], [300.0, 0.0]),
            (Misra1c, vec![636.4, 2.1e-4], [300.0, 0.0]),
            (Misra1d, vec![437.4, 3.0e-4], [300.0, 0.0]),
            (Nelson, vec![2.59, 5.6e-9, -0.0577], [4.0, 200.0]),
            (Rat42, vec![72.5, 2.62, 0.0674], [30.0, 0.0]),
            (Rat43, vec![699.6, 5.28, 0.76, 1.28], [5.0, 0.0]),
            (Roszman1, vec![0.2, -6.2e-6, 1204.5, -181.3], [-1000.0, 0.0]),
        ];
        for (m, b, x) in cases {
            assert_eq!(b.len(), m.num_params(), "{m:?}");
            let mut g = vec![0.0; b.len()];
            let mut tmp = vec![0.0; b.len()];
            m.eval(&x, &b, &mut g);
            for k in 0..b.len() {
                let h = 1e-6 * b[k].abs().max(1e-8);
                let (mut bp, mut bm) = (b.clone(), b.clone());
                bp[k] += h;
                bm[k] -= h;
                let fd = (m.eval(&x, &bp, &mut tmp) - m.eval(&x, &bm, &mut tmp)) / (2.0 * h);
                let f = m.eval(&x, &b, &mut tmp);
                let tol = 1e-6 * g[k].abs() + 1e-8 * f.abs() / b[k].abs() + 1e-12;
                assert!(
                    (fd - g[k]).abs() <= tol,
                    "{m:?} d/db{}: analytic {} fd {fd}",
                    k + 1,
                    g[k]
                );
            }
        }
    }

    #[test]
    fn malformed_files_name_the_line() {
        let good = "Dataset Name:  Misra1a  (Misra1a.dat)\n\
            b1 =   500   250   2.3894212918E+02  2.7E+00\n\
            b2 =  0.0001 0.0005 5.5015643181E-04  7.2E-06\n\
            Residual Sum of Squares:   1.2455138894E-01\n\
            Data:   y   x\n 10.07E0 77.6E0\n 14.73E0 114.9E0\n 17.94E0 141.1E0\n";
        let p = parse_nist(good, "m.dat").unwrap();
        assert_eq!((p.y.len(), p.certified.len()), (3, 2));
        let bad_row = good.replace(" 14.73E0 114.9E0", " 14.73E0 abc");
        match parse_nist(&bad_row, "m.dat") {
            Err(SolverError::Parse { file, line, .. }) => {
                assert_eq!((file.as_str(), line), ("m.dat", 7))
            }
            other => panic!("{other:?}"),
        }
        let short_row = good.replace(" 17.94E0 141.1E0", " 17.94E0");
        match parse_nist(&short_row, "m.dat") {
            Err(SolverError::Parse { line, .. }) => assert_eq!(line, 8),
            other => panic!("{other:?}"),
        }
        let bad_param = good.replace("0.0001 0.0005", "0.0001 x");
        match parse_nist(&bad_param, "m.dat") {
            Err(SolverError::Parse { line, msg, .. }) => assert_eq!(line, 3, "{msg}"),
            other => panic!("{other:?}"),
        }
        let no_rss = good.replace("Residual Sum of Squares:   1.2455138894E-01\n", "");
        assert!(matches!(
            parse_nist(&no_rss, "m.dat"),
            Err(SolverError::Parse { .. })
        ));
        let unknown = good.replace("Misra1a", "Nothing");
        assert!(
            parse_nist(&unknown, "x.dat")
                .unwrap_err()
                .to_string()
                .contains("Nothing")
        );
    }
}
