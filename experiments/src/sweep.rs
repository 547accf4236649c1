//! Sweeps: an experiment is a list of independent *cells* (one parameter combination and seed
//! each). Cells run in parallel on one machine (rayon, `--jobs`), or one per task of a Slurm array
//! job on a cluster (`--emit-slurm DIR` writes the job script, each task runs the same binary with
//! `--cell K`), and `ftq report DIR` merges the per-cell results into one CSV and Markdown table.
//!
//! On disk, a sweep directory holds:
//! - `sweep.json`: the manifest (experiment name, the list of cells as JSON);
//! - `cells/cell_<k>.json`: the result of cell k, `{"cell": .., "row": ..}` or `{"cell": .., "error": ..}`;
//! - `results.csv`, `results.md`: the merged table (written by the local run or `ftq report`).
//!
//! A cell's result is written as soon as the cell ends (atomically, via a temporary file and a
//! rename), so a killed sweep keeps every finished cell and can be completed with `--cell`.

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Command-line options every sweep binary takes.
#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    /// Worker threads for the cells (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only cell K (0-based) and write its result; used by cluster array tasks.
    #[arg(long)]
    pub cell: Option<usize>,
    /// Write a Slurm array job for this sweep into DIR instead of running it.
    #[arg(long, value_name = "DIR")]
    pub emit_slurm: Option<PathBuf>,
    /// Output directory (default: results/<experiment>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Do not show a progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Skip cells whose result is already stored without error (continue an interrupted sweep).
    #[arg(long)]
    pub resume: bool,
    /// Run only the cells whose field KEY equals VALUE (`--only camera=frames`; repeatable, all
    /// must match). The report still merges every stored cell.
    #[arg(long, value_name = "KEY=VALUE")]
    pub only: Vec<String>,
}

/// One `--only KEY=VALUE` filter.
#[derive(Debug, Clone, PartialEq)]
pub struct CellFilter {
    key: String,
    value: String,
}

impl CellFilter {
    /// Parse `KEY=VALUE`.
    pub fn parse(s: &str) -> Result<Self> {
        let Some((k, v)) = s.split_once('=') else {
            bail!("--only {s:?}: expected KEY=VALUE, e.g. camera=frames");
        };
        Ok(CellFilter {
            key: k.trim().to_string(),
            value: v.trim().to_string(),
        })
    }

    /// Does `cell` (as JSON) match? Numbers compare numerically, everything else as text.
    /// An unknown key is an error naming the cell's fields.
    pub fn matches(&self, cell: &Value) -> Result<bool> {
        let Some(field) = cell.get(&self.key) else {
            let known: Vec<String> = cell
                .as_object()
                .map(|o| o.keys().cloned().collect())
                .unwrap_or_default();
            bail!(
                "--only {}: cells have no field {:?} (fields: {})",
                self.key,
                self.key,
                known.join(", ")
            );
        };
        Ok(match field {
            Value::Number(n) => match (n.as_f64(), self.value.parse::<f64>()) {
                (Some(a), Ok(b)) => (a - b).abs() <= 1e-9 * a.abs().max(1.0),
                _ => false,
            },
            Value::String(s) => *s == self.value,
            Value::Bool(b) => self.value == if *b { "true" } else { "false" },
            other => serde_json::to_string(other).is_ok_and(|t| t == self.value),
        })
    }
}

fn read_cell(path: &Path) -> Option<CellResult<Value, Value>> {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<CellResult<Value, Value>>(&t).ok())
}

/// Whether a stored result is `cell`'s and finished without error.
fn finished_as(r: &CellResult<Value, Value>, cell: &Value) -> bool {
    r.cell == *cell && r.row.is_some() && r.error.is_none()
}

/// The stored results of a sweep directory after [`reconcile_stored`].
#[derive(Debug, Default)]
struct Reconciled {
    /// Results re-stored under their cell's current index.
    reindexed: usize,
    /// Files moved to `cells/stale/`.
    stale: usize,
    /// `done[k]`: cell k has a finished result stored at its own index.
    done: Vec<bool>,
}

/// Bring the stored results of `dir` in line with the cell list `cells` before a local run.
///
/// The cell list depends on the command line (`--seeds`, ...), so the same cell can have another
/// index than when it was stored. A finished result whose cell is in the list is re-stored under
/// that cell's index (so `--resume` keeps it); a stored file whose cell is not the list's cell at
/// its own index is moved to `cells/stale/` (kept, but no longer merged into the report). Each
/// cell file is read once.
fn reconcile_stored(dir: &Path, cells: &[Value]) -> Result<Reconciled> {
    let mut out = Reconciled {
        done: vec![false; cells.len()],
        ..Default::default()
    };
    let cells_dir = dir.join("cells");
    let Ok(rd) = std::fs::read_dir(&cells_dir) else {
        return Ok(out);
    };
    // Every .json file in cells/, with its parsed result (None: unreadable).
    let mut stored: Vec<(PathBuf, Option<CellResult<Value, Value>>)> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| {
            let r = read_cell(&p);
            (p, r)
        })
        .collect();
    stored.sort_by(|a, b| a.0.cmp(&b.0));
    let originals = stored.clone();
    let at_own_index = |p: &Path, r: &CellResult<Value, Value>| {
        r.index < cells.len() && r.cell == cells[r.index] && p == cell_path(dir, r.index)
    };
    for (k, cell) in cells.iter().enumerate() {
        let own = cell_path(dir, k);
        if stored
            .iter()
            .any(|(p, r)| *p == own && r.as_ref().is_some_and(|r| finished_as(r, cell)))
        {
            out.done[k] = true;
            continue;
        }
        // Search the files as they were read: a file re-stored earlier in this loop may have
        // held the result this cell needs.
        let Some(r) = originals
            .iter()
            .filter_map(|(_, r)| r.as_ref())
            .find(|r| finished_as(r, cell))
        else {
            continue;
        };
        let moved = CellResult {
            index: k,
            cell: r.cell.clone(),
            row: r.row.clone(),
            error: None,
        };
        write_atomic(&own, serde_json::to_string_pretty(&moved)?.as_bytes())?;
        match stored.iter_mut().find(|(p, _)| *p == own) {
            Some(slot) => slot.1 = Some(moved),
            None => stored.push((own, Some(moved))),
        }
        out.done[k] = true;
        out.reindexed += 1;
    }
    // Every file that is now not the list's cell at its own index is stale.
    for (p, r) in &stored {
        if r.as_ref().is_some_and(|r| at_own_index(p, r)) {
            continue;
        }
        let stale_dir = cells_dir.join("stale");
        std::fs::create_dir_all(&stale_dir)
            .with_context(|| format!("creating {}", stale_dir.display()))?;
        let name = p.file_name().expect("a file in cells/");
        let mut to = stale_dir.join(name);
        let mut n = 1;
        while to.exists() {
            to = stale_dir.join(format!("{}.{n}", name.to_string_lossy()));
            n += 1;
        }
        std::fs::rename(p, &to)
            .with_context(|| format!("moving {} to {}", p.display(), to.display()))?;
        out.stale += 1;
    }
    Ok(out)
}

/// The indices of the cells the command line asks to run; `done[k]` says cell k is already
/// finished (skipped with `--resume`).
fn selected_cells<C: Serialize>(
    cells: &[C],
    args: &SweepArgs,
    done: &[bool],
) -> Result<Vec<usize>> {
    let filters: Vec<CellFilter> = args
        .only
        .iter()
        .map(|s| CellFilter::parse(s))
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for (k, c) in cells.iter().enumerate() {
        let v = serde_json::to_value(c)?;
        let mut keep = true;
        for f in &filters {
            keep &= f.matches(&v)?;
        }
        if keep && !(args.resume && done.get(k).copied().unwrap_or(false)) {
            out.push(k);
        }
    }
    Ok(out)
}

/// An experiment as a sweep of independent cells.
pub trait Experiment: Sync {
    /// One parameter combination (and seed).
    type Cell: Serialize + DeserializeOwned + Send + Sync + Clone;
    /// The result of one cell.
    type Row: Serialize + DeserializeOwned + Send;

    /// Name, used for the default output directory `results/<name>`.
    fn name(&self) -> &'static str;
    /// Every cell of the sweep, in a fixed order (cell k is `cells()[k]`).
    fn cells(&self) -> Vec<Self::Cell>;
    /// Run one cell; `dir` is the sweep directory (for logs the cell wants to keep).
    fn run_cell(&self, cell: &Self::Cell, dir: &Path) -> Result<Self::Row>;
    /// Write the experiment's own report (tables, plots) from all finished cells.
    fn report(&self, results: &[CellResult<Self::Cell, Self::Row>], dir: &Path) -> Result<()>;
}

/// The stored result of one cell.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CellResult<C, R> {
    pub index: usize,
    pub cell: C,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub row: Option<R>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    experiment: String,
    cells: Vec<Value>,
}

fn cell_path(dir: &Path, k: usize) -> PathBuf {
    dir.join("cells").join(format!("cell_{k:04}.json"))
}

/// Write `bytes` to `path` atomically (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating directory {}", parent.display()))?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

fn write_manifest<E: Experiment>(exp: &E, cells: &[E::Cell], dir: &Path) -> Result<()> {
    let manifest = Manifest {
        experiment: exp.name().to_string(),
        cells: cells
            .iter()
            .map(serde_json::to_value)
            .collect::<Result<_, _>>()?,
    };
    write_atomic(
        &dir.join("sweep.json"),
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )
}

fn run_one<E: Experiment>(exp: &E, k: usize, cell: &E::Cell, dir: &Path) -> Result<()> {
    let result = match exp.run_cell(cell, dir) {
        Ok(row) => CellResult {
            index: k,
            cell: cell.clone(),
            row: Some(row),
            error: None,
        },
        Err(e) => CellResult {
            index: k,
            cell: cell.clone(),
            row: None,
            error: Some(format!("{e:#}")),
        },
    };
    write_atomic(
        &cell_path(dir, k),
        serde_json::to_string_pretty(&result)?.as_bytes(),
    )
}

/// Load every finished cell of a sweep directory, in cell order.
pub fn load_results<C: DeserializeOwned, R: DeserializeOwned>(
    dir: &Path,
) -> Result<Vec<CellResult<C, R>>> {
    let cells_dir = dir.join("cells");
    let mut out = Vec::new();
    let rd = std::fs::read_dir(&cells_dir)
        .with_context(|| format!("reading {} (no finished cells?)", cells_dir.display()))?;
    let mut paths: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    for p in paths {
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let r: CellResult<C, R> =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        out.push(r);
    }
    out.sort_by_key(|r| r.index);
    Ok(out)
}

/// Run a sweep as the command line asks: everything locally in parallel, one cell, or emit a
/// Slurm job. Returns the sweep directory.
pub fn run_sweep<E: Experiment>(exp: &E, args: &SweepArgs) -> Result<PathBuf> {
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(exp.name()));
    let cells = exp.cells();
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    write_manifest(exp, &cells, &dir)?;

    if let Some(slurm_dir) = &args.emit_slurm {
        let script = emit_slurm(exp.name(), cells.len(), &dir, slurm_dir)?;
        println!(
            "wrote {} ({} cells); submit with `sbatch {}`, then merge with `ftq report {}`",
            script.display(),
            cells.len(),
            script.display(),
            dir.display()
        );
        return Ok(dir);
    }

    if let Some(k) = args.cell {
        let Some(cell) = cells.get(k) else {
            bail!(
                "--cell {k} is out of range: this sweep has {} cells (0..{})",
                cells.len(),
                cells.len()
            );
        };
        run_one(exp, k, cell, &dir)?;
        return Ok(dir);
    }

    let cell_values: Vec<Value> = cells
        .iter()
        .map(serde_json::to_value)
        .collect::<Result<_, _>>()?;
    let stored = reconcile_stored(&dir, &cell_values)?;
    let (reindexed, stale) = (stored.reindexed, stored.stale);
    if (reindexed > 0 || stale > 0) && !args.quiet {
        eprintln!(
            "{}: {reindexed} stored cell(s) re-indexed to the current cell list, {stale} stale \
             file(s) moved to {}",
            exp.name(),
            dir.join("cells").join("stale").display()
        );
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()
        .context("building the worker pool")?;
    let todo = selected_cells(&cells, args, &stored.done)?;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(todo.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} cells {msg}",
        )
        .expect("static template"),
    );
    bar.set_prefix(exp.name());
    let failures: Vec<String> = pool.install(|| {
        todo.par_iter()
            .filter_map(|&k| {
                let r = run_one(exp, k, &cells[k], &dir);
                bar.inc(1);
                r.err().map(|e| format!("cell {k}: {e:#}"))
            })
            .collect()
    });
    bar.finish_and_clear();
    if !failures.is_empty() {
        bail!("could not store results: {}", failures.join("; "));
    }
    report_dir(exp, &dir)?;
    Ok(dir)
}

/// Merge the finished cells of `dir`: the generic CSV/Markdown table and the experiment's own
/// report.
pub fn report_dir<E: Experiment>(exp: &E, dir: &Path) -> Result<()> {
    let results: Vec<CellResult<E::Cell, E::Row>> = load_results(dir)?;
    let values: Vec<CellResult<Value, Value>> = load_results(dir)?;
    write_generic_tables(&values, dir)?;
    exp.report(&results, dir)
}

/// Flatten a JSON object into `prefix.key` columns.
fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        Value::Null => out.push((prefix.to_string(), String::new())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

/// A CSV table from a header and rows (fields with a comma, quote or newline are quoted).
pub fn csv_table<H: AsRef<str>>(header: &[H], rows: &[Vec<String>]) -> String {
    let field = |f: &str| {
        if f.contains([',', '"', '\n']) {
            format!("\"{}\"", f.replace('"', "\"\""))
        } else {
            f.to_string()
        }
    };
    let line = |fields: &mut dyn Iterator<Item = &str>| {
        let mut l = fields.map(field).collect::<Vec<_>>().join(",");
        l.push('\n');
        l
    };
    let mut s = line(&mut header.iter().map(|h| h.as_ref()));
    for r in rows {
        s.push_str(&line(&mut r.iter().map(String::as_str)));
    }
    s
}

/// A Markdown table from a header and rows (newlines inside a field become spaces).
pub fn markdown_table<H: AsRef<str>>(header: &[H], rows: &[Vec<String>]) -> String {
    let header: Vec<&str> = header.iter().map(|h| h.as_ref()).collect();
    let mut s = format!(
        "| {} |\n|{}\n",
        header.join(" | "),
        " --- |".repeat(header.len())
    );
    for r in rows {
        s.push_str(&format!("| {} |\n", r.join(" | ").replace('\n', " ")));
    }
    s
}

/// Write `results.csv` and `results.md` with one row per cell and the union of all columns.
pub fn write_generic_tables(results: &[CellResult<Value, Value>], dir: &Path) -> Result<()> {
    let mut rows: Vec<Vec<(String, String)>> = Vec::new();
    let mut columns: Vec<String> = vec!["index".into()];
    for r in results {
        let mut row = vec![("index".to_string(), r.index.to_string())];
        flatten("cell", &r.cell, &mut row);
        if let Some(v) = &r.row {
            flatten("", v, &mut row);
        }
        row.push(("error".to_string(), r.error.clone().unwrap_or_default()));
        for (k, _) in &row {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
        rows.push(row);
    }
    let get = |row: &Vec<(String, String)>, c: &str| {
        row.iter()
            .find(|(k, _)| k == c)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    };
    let table: Vec<Vec<String>> = rows
        .iter()
        .map(|row| columns.iter().map(|c| get(row, c)).collect())
        .collect();
    let csv = csv_table(&columns, &table);
    let md = markdown_table(&columns, &table);
    write_atomic(&dir.join("results.csv"), csv.as_bytes())?;
    write_atomic(&dir.join("results.md"), md.as_bytes())?;
    Ok(())
}

/// Write a Slurm array job running every cell of the sweep; returns the script path.
pub fn emit_slurm(
    name: &str,
    n_cells: usize,
    sweep_dir: &Path,
    slurm_dir: &Path,
) -> Result<PathBuf> {
    if n_cells == 0 {
        bail!("sweep `{name}` has no cells");
    }
    std::fs::create_dir_all(slurm_dir)
        .with_context(|| format!("creating {}", slurm_dir.display()))?;
    let exe = std::env::current_exe().context("locating the running binary")?;
    let sweep_abs = std::path::absolute(sweep_dir).unwrap_or_else(|_| sweep_dir.to_path_buf());
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    // Drop --emit-slurm DIR / --emit-slurm=DIR and any --cell / --out from the forwarded args.
    let mut forwarded = Vec::new();
    let mut skip_next = false;
    for a in args.drain(..) {
        if skip_next {
            skip_next = false;
            continue;
        }
        if a == "--emit-slurm" || a == "--cell" || a == "--out" || a == "--jobs" {
            skip_next = true;
            continue;
        }
        if a.starts_with("--emit-slurm=")
            || a.starts_with("--cell=")
            || a.starts_with("--out=")
            || a.starts_with("--jobs=")
        {
            continue;
        }
        forwarded.push(a);
    }
    let quoted: Vec<String> = forwarded.iter().map(|a| shell_quote(a)).collect();
    let script = format!(
        "#!/bin/bash\n\
         #SBATCH --job-name=ftq-{name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --output={log}/slurm-%A_%a.out\n\
         # One cell per array task; merge afterwards with: ftq report {dir}\n\
         set -euo pipefail\n\
         {exe} {args} --jobs 1 --quiet --out {dir} --cell \"$SLURM_ARRAY_TASK_ID\"\n",
        last = n_cells - 1,
        log = shell_quote(&slurm_dir.display().to_string()),
        dir = shell_quote(&sweep_abs.display().to_string()),
        exe = shell_quote(&exe.display().to_string()),
        args = quoted.join(" "),
    );
    let path = slurm_dir.join(format!("{name}.sbatch"));
    write_atomic(&path, script.as_bytes())?;
    Ok(path)
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The experiment named in a sweep directory's manifest.
pub fn manifest_experiment(dir: &Path) -> Result<String> {
    let p = dir.join("sweep.json");
    let text = std::fs::read_to_string(&p).with_context(|| {
        format!(
            "reading {} (is {} a sweep directory?)",
            p.display(),
            dir.display()
        )
    })?;
    let m: Manifest =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
    Ok(m.experiment)
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Squares;
    impl Experiment for Squares {
        type Cell = (u32, u64);
        type Row = serde_json::Map<String, Value>;
        fn name(&self) -> &'static str {
            "squares"
        }
        fn cells(&self) -> Vec<Self::Cell> {
            (0..6).map(|i| (i, 100 + i as u64)).collect()
        }
        fn run_cell(&self, cell: &Self::Cell, _dir: &Path) -> Result<Self::Row> {
            if cell.0 == 4 {
                bail!("cell four fails on purpose");
            }
            let mut m = serde_json::Map::new();
            m.insert("square".into(), (cell.0 * cell.0).into());
            Ok(m)
        }
        fn report(&self, results: &[CellResult<Self::Cell, Self::Row>], dir: &Path) -> Result<()> {
            let sum: u64 = results
                .iter()
                .filter_map(|r| r.row.as_ref())
                .map(|m| m["square"].as_u64().unwrap())
                .sum();
            write_atomic(&dir.join("sum.txt"), sum.to_string().as_bytes())
        }
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ftq-sweep-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn args(out: &Path) -> SweepArgs {
        SweepArgs {
            jobs: Some(2),
            cell: None,
            emit_slurm: None,
            out: Some(out.to_path_buf()),
            quiet: true,
            resume: false,
            only: Vec::new(),
        }
    }

    #[test]
    fn only_filters_match_fields_and_reject_unknown_keys() {
        let cell = serde_json::json!({"camera": "frames", "env_lux": 50.0, "seed": 2});
        let m = |s: &str| CellFilter::parse(s).unwrap().matches(&cell);
        assert!(m("camera=frames").unwrap());
        assert!(!m("camera=events").unwrap());
        assert!(m("env_lux=50").unwrap());
        assert!(!m("env_lux=5").unwrap());
        assert!(m("seed=2").unwrap());
        let e = m("lux=50").unwrap_err().to_string();
        assert!(e.contains("no field") && e.contains("env_lux"), "{e}");
        assert!(CellFilter::parse("camera").is_err());
    }

    #[test]
    fn resume_reruns_only_failed_cells() {
        let dir = tmpdir("resume");
        run_sweep(&Squares, &args(&dir)).unwrap();
        // Overwrite a finished cell's result with a marker: a resumed run must keep it.
        let marker = CellResult::<(u32, u64), Value> {
            index: 1,
            cell: (1, 101),
            row: Some(serde_json::json!({"square": 1000})),
            error: None,
        };
        write_atomic(
            &cell_path(&dir, 1),
            serde_json::to_string(&marker).unwrap().as_bytes(),
        )
        .unwrap();
        let mut a = args(&dir);
        a.resume = true;
        let values: Vec<Value> = Squares
            .cells()
            .iter()
            .map(|c| serde_json::to_value(c).unwrap())
            .collect();
        let stored = reconcile_stored(&dir, &values).unwrap();
        assert_eq!((stored.reindexed, stored.stale), (0, 0));
        let todo = selected_cells(&Squares.cells(), &a, &stored.done).unwrap();
        assert_eq!(todo, vec![4], "only the failed cell is run again");
        run_sweep(&Squares, &a).unwrap();
        let sum = std::fs::read_to_string(dir.join("sum.txt")).unwrap();
        // 0 + 1000 (kept marker) + 4 + 9 + 25, cell 4 still fails.
        assert_eq!(sum, "1038");
    }

    /// `Squares` with another cell list, as a different `--seeds` would give.
    struct Listed(Vec<(u32, u64)>);
    impl Experiment for Listed {
        type Cell = (u32, u64);
        type Row = serde_json::Map<String, Value>;
        fn name(&self) -> &'static str {
            "squares"
        }
        fn cells(&self) -> Vec<Self::Cell> {
            self.0.clone()
        }
        fn run_cell(&self, cell: &Self::Cell, dir: &Path) -> Result<Self::Row> {
            Squares.run_cell(cell, dir)
        }
        fn report(&self, results: &[CellResult<Self::Cell, Self::Row>], dir: &Path) -> Result<()> {
            Squares.report(results, dir)
        }
    }

    #[test]
    fn resume_after_the_cell_list_changed_keeps_results_by_cell_not_index() {
        let dir = tmpdir("relist");
        run_sweep(&Squares, &args(&dir)).unwrap();
        // Mark cell (3, 103), stored at index 3, so we can see whether it is kept or re-run.
        let marker = CellResult::<(u32, u64), Value> {
            index: 3,
            cell: (3, 103),
            row: Some(serde_json::json!({"square": 1000})),
            error: None,
        };
        write_atomic(
            &cell_path(&dir, 3),
            serde_json::to_string(&marker).unwrap().as_bytes(),
        )
        .unwrap();
        let listed = Listed(vec![(5, 105), (3, 103), (1, 101), (7, 107)]);
        let mut a = args(&dir);
        a.resume = true;
        run_sweep(&listed, &a).unwrap();
        // 25 (re-indexed) + 1000 (the kept marker, now at index 1) + 1 + 49 (new cell).
        let sum = std::fs::read_to_string(dir.join("sum.txt")).unwrap();
        assert_eq!(sum, "1075");
        let r: Vec<CellResult<(u32, u64), Value>> = load_results(&dir).unwrap();
        let cells: Vec<_> = r.iter().map(|r| (r.index, r.cell)).collect();
        assert_eq!(
            cells,
            vec![(0, (5, 105)), (1, (3, 103)), (2, (1, 101)), (3, (7, 107))]
        );
        // The old files that no longer match their index (3, 4 and 5: (3, 103) was copied to
        // index 1, (5, 105) to index 0, (4, 104) is not in the list) are kept aside, not deleted.
        let stale = std::fs::read_dir(dir.join("cells").join("stale"))
            .unwrap()
            .count();
        assert_eq!(stale, 3);
        // Without --resume every cell runs again, and the marker is gone.
        run_sweep(&listed, &args(&dir)).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("sum.txt")).unwrap(), "84");
    }

    #[test]
    fn split_cells_merge_like_the_full_run() {
        let full = tmpdir("full");
        run_sweep(&Squares, &args(&full)).unwrap();
        let split = tmpdir("split");
        for k in 0..6 {
            let mut a = args(&split);
            a.cell = Some(k);
            run_sweep(&Squares, &a).unwrap();
        }
        report_dir(&Squares, &split).unwrap();
        for f in ["results.csv", "results.md", "sum.txt"] {
            let a = std::fs::read_to_string(full.join(f)).unwrap();
            let b = std::fs::read_to_string(split.join(f)).unwrap();
            assert_eq!(a, b, "{f}");
        }
        assert_eq!(std::fs::read_to_string(full.join("sum.txt")).unwrap(), "39");
        let csv = std::fs::read_to_string(full.join("results.csv")).unwrap();
        assert!(csv.contains("cell four fails on purpose"), "{csv}");
        assert_eq!(manifest_experiment(&full).unwrap(), "squares");
        let mut a = args(&split);
        a.cell = Some(6);
        let e = run_sweep(&Squares, &a).unwrap_err().to_string();
        assert!(e.contains("out of range"), "{e}");
    }

    #[test]
    fn slurm_script_has_one_task_per_cell() {
        let out = tmpdir("slurm");
        let mut a = args(&out);
        a.emit_slurm = Some(out.join("slurm"));
        run_sweep(&Squares, &a).unwrap();
        let s = std::fs::read_to_string(out.join("slurm/squares.sbatch")).unwrap();
        assert!(s.contains("#SBATCH --array=0-5"), "{s}");
        assert!(s.contains("--cell \"$SLURM_ARRAY_TASK_ID\""), "{s}");
        assert!(!out.join("cells").exists(), "emitting must not run cells");
    }
}
