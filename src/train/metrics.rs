//! `metrics.csv` and `losses.png` of a run. One row per report: `kind` is `train` (mean losses
//! since the previous report, unweighted, and their weighted total; the learning rate; steps/s)
//! or `val` (the epoch's validation scores, in percent). Both files are rewritten whole and
//! atomically at every epoch end, so an interrupted run leaves the last complete ones.

use std::io::Write;

use super::error::TrainError;
use super::report::Validation;
use super::run_dir::RunDir;
use crate::render::plot::line_chart;
use crate::util::AtomicFile;

const VAL_COLUMNS: [&str; 6] = ["val_nc", "val_dac", "val_ttc", "val_comfort", "val_ep", "val_pdms"];

pub struct Log {
    names: Vec<String>,
    header: String,
    lines: Vec<String>,
    /// (step, losses) of the train rows, for the plot.
    series: Vec<(u64, Vec<f64>)>,
    /// The plot's title and whether its y axis is logarithmic.
    plot: (String, bool),
}

fn header(names: &[String]) -> String {
    let mut h = vec!["kind".to_string(), "step".into(), "epoch".into(), "lr".into()];
    h.extend(names.iter().cloned());
    h.push("total".into());
    h.push("steps_per_s".into());
    h.extend(VAL_COLUMNS.iter().map(|s| s.to_string()));
    h.join(",")
}

impl Log {
    /// A new log, or (when resuming) the run's rows so far.
    pub fn open(run: &RunDir, resume: bool, names: Vec<String>) -> Result<Self, TrainError> {
        let header = header(&names);
        let mut log =
            Self { names, header, lines: Vec::new(), series: Vec::new(), plot: ("training losses".into(), true) };
        let path = run.metrics();
        if resume && path.exists() {
            let text = std::fs::read_to_string(&path).map_err(TrainError::io(&path))?;
            let mut it = text.lines();
            if it.next() != Some(log.header.as_str()) {
                return Err(TrainError::MetricsColumns(path));
            }
            for line in it {
                let f: Vec<&str> = line.split(',').collect();
                if f.first() == Some(&"train") {
                    let step =
                        f.get(1).and_then(|s| s.parse().ok()).ok_or_else(|| TrainError::MetricsRow(path.clone()))?;
                    let v = f[4..4 + log.names.len() + 1].iter().map(|x| x.parse().unwrap_or(f64::NAN)).collect();
                    log.series.push((step, v));
                }
                log.lines.push(line.to_owned());
            }
        }
        Ok(log)
    }

    /// Plots under `title`, on a linear y axis unless `log_y` (for columns that go negative).
    pub fn plot_as(mut self, title: &str, log_y: bool) -> Self {
        self.plot = (title.to_owned(), log_y);
        self
    }

    pub fn step(&mut self, step: u64, epoch: u64, lr: f32, means: &[(String, f32)], steps_per_s: f64) {
        let mut row = vec!["train".to_string(), step.to_string(), epoch.to_string(), format!("{lr:.3e}")];
        row.extend(means.iter().map(|m| format!("{:.6}", m.1)));
        row.push(format!("{steps_per_s:.3}"));
        row.extend(VAL_COLUMNS.iter().map(|_| String::new()));
        self.lines.push(row.join(","));
        self.series.push((step, means.iter().map(|m| m.1 as f64).collect()));
    }

    pub fn validation(&mut self, step: u64, epoch: u64, v: &Validation) {
        let mut row = vec!["val".to_string(), step.to_string(), epoch.to_string(), String::new()];
        row.extend((0..self.names.len() + 2).map(|_| String::new()));
        row.extend([v.nc, v.dac, v.ttc, v.comfort, v.ep, v.pdms].iter().map(|x| format!("{x:.3}")));
        self.lines.push(row.join(","));
    }

    /// Writes metrics.csv and losses.png into the run.
    pub fn write(&self, run: &RunDir) -> Result<(), TrainError> {
        let path = run.metrics();
        let mut f = AtomicFile::create(&path).map_err(TrainError::io(&path))?;
        writeln!(f, "{}", self.header).map_err(TrainError::io(&path))?;
        for l in &self.lines {
            writeln!(f, "{l}").map_err(TrainError::io(&path))?;
        }
        f.commit().map_err(TrainError::io(&path))?;
        let mut names = self.names.clone();
        names.push("total".into());
        let series: Vec<(String, Vec<(f64, f64)>)> = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), self.series.iter().map(|(s, v)| (*s as f64, v[i])).collect()))
            .collect();
        let png = run.plot();
        line_chart(&self.plot.0, "step", &series, self.plot.1).save_png(&png).map_err(TrainError::io(&png))
    }
}
