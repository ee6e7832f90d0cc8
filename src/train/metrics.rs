//! Training metrics: one CSV row per log step (`RUN_DIR/metrics.csv`, validation columns filled where a
//! validation ran) and `RUN_DIR/training.png` with the loss terms, learning rate, and for both VQs the
//! perplexity and the fraction of codes used, plus the held-out loss and open-loop action error.

use crate::util::plot::{self, Panel, PlotError, Series};
use std::io::Write;
use std::path::{Path, PathBuf};

pub const COLUMNS: [&str; 16] = [
    "step", "learning_rate", "loss", "action_loss", "unet_codebook_loss", "unet_commitment_loss", "unet_perplexity", "unet_fraction_used",
    "language_codebook_loss", "language_commitment_loss", "language_perplexity", "language_fraction_used", "samples_per_s",
    "val_action_loss", "val_action_rmse_rad", "val_executed_rmse_rad",
];

/// One row; None is an empty cell.
pub type Row = [Option<f64>; 16];

pub struct MetricsLog {
    pub csv: PathBuf,
    pub png: PathBuf,
    rows: Vec<Row>,
}

fn parse_row(line: &str) -> Option<Row> {
    let cells: Vec<&str> = line.split(',').collect();
    if cells.len() != COLUMNS.len() {
        return None;
    }
    let mut row = [None; 16];
    for (r, c) in row.iter_mut().zip(cells) {
        *r = if c.is_empty() { None } else { Some(c.parse().ok()?) };
    }
    Some(row)
}

impl MetricsLog {
    /// Opens `dir/metrics.csv`, keeping rows up to `resume_step` (rows logged after the last saved
    /// state are dropped, so a resumed run's log has no duplicates); a fresh run starts empty.
    pub fn open(dir: &Path, resume_step: Option<i64>) -> std::io::Result<Self> {
        let csv = dir.join("metrics.csv");
        let mut rows = Vec::new();
        if let (Some(step), Ok(text)) = (resume_step, std::fs::read_to_string(&csv)) {
            rows = text.lines().skip(1).filter_map(parse_row).filter(|r| r[0].is_some_and(|s| s as i64 <= step)).collect();
        }
        let log = Self { csv, png: dir.join("training.png"), rows };
        log.rewrite()?;
        Ok(log)
    }

    /// Rewrites the whole file atomically (rows are appended afterwards).
    fn rewrite(&self) -> std::io::Result<()> {
        let mut f = Vec::new();
        writeln!(f, "{}", COLUMNS.join(","))?;
        for r in &self.rows {
            Self::write_row(&mut f, r)?;
        }
        crate::util::durable::write(&self.csv, f)
    }

    fn write_row(f: &mut impl Write, r: &Row) -> std::io::Result<()> {
        let cells: Vec<String> = r.iter().map(|c| c.map_or(String::new(), |v| format!("{v}"))).collect();
        writeln!(f, "{}", cells.join(","))
    }

    /// Appends a row (merging it into the last one when both are for the same step).
    pub fn push(&mut self, row: Row) -> std::io::Result<()> {
        if let Some(last) = self.rows.last_mut().filter(|l| l[0] == row[0]) {
            for (a, b) in last.iter_mut().zip(row) {
                if b.is_some() {
                    *a = b;
                }
            }
            return self.rewrite();
        }
        self.rows.push(row);
        let mut f = std::fs::OpenOptions::new().append(true).open(&self.csv)?;
        Self::write_row(&mut f, &row)
    }

    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    fn series(&self, column: &str, label: &str, colour: usize) -> Series {
        let c = COLUMNS.iter().position(|n| *n == column).expect("known column");
        let points = self.rows.iter().filter_map(|r| Some((r[0]?, r[c]?))).filter(|(_, y)| y.is_finite()).collect();
        Series { label: label.into(), points, colour, dashed: false }
    }

    pub fn plot(&self) -> Result<(), PlotError> {
        let panel = |title: &str, y: &str, series: Vec<Series>| Panel { title: title.into(), x_label: "step".into(), y_label: y.into(), series };
        let panels = vec![
            panel("loss terms", "loss", vec![self.series("loss", "total", 0), self.series("action_loss", "action (diffusion or MSE)", 1), self.series("unet_codebook_loss", "U-Net codebook", 2), self.series("language_codebook_loss", "language codebook", 3)]),
            panel("learning rate", "lr", vec![self.series("learning_rate", "AdamW", 0)]),
            panel("codebook perplexity", "perplexity", vec![self.series("unet_perplexity", "U-Net VQ", 0), self.series("language_perplexity", "language VQ", 1)]),
            panel("fraction of codes used", "fraction", vec![self.series("unet_fraction_used", "U-Net VQ", 0), self.series("language_fraction_used", "language VQ", 1)]),
            panel("held-out action loss", "loss", vec![self.series("val_action_loss", "validation", 0)]),
            panel("held-out open-loop error", "RMS (rad)", vec![self.series("val_action_rmse_rad", "chunk (H)", 0), self.series("val_executed_rmse_rad", "executed (T_a)", 1)]),
        ];
        plot::draw_panels(&self.png, &panels, 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_drops_rows_after_the_saved_step() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = MetricsLog::open(dir.path(), None).unwrap();
        for s in [0.0, 10.0, 20.0] {
            let mut r = [None; 16];
            r[0] = Some(s);
            r[2] = Some(1.0 / (s + 1.0));
            log.push(r).unwrap();
        }
        let mut v = [None; 16];
        v[0] = Some(20.0);
        v[14] = Some(0.5);
        log.push(v).unwrap();
        let reopened = MetricsLog::open(dir.path(), Some(10)).unwrap();
        assert_eq!(reopened.rows().len(), 2);
        let all = MetricsLog::open(dir.path(), Some(100));
        assert!(all.unwrap().rows().len() == 2, "the reopen at step 10 rewrote the file");
        let text = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        assert_eq!(text.lines().next().unwrap(), COLUMNS.join(","));
    }
}
