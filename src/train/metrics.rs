//! Training metrics: one CSV row per log step (`RUN_DIR/metrics.csv`, validation columns filled where a
//! validation ran) and `RUN_DIR/training.png` with the loss terms, learning rate, gradient norm, and for both VQs the
//! perplexity and the fraction of codes used, plus the held-out loss and open-loop action error.

use crate::util::plot::{self, Panel, PlotError, Series};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Declares the row struct, its column names (the CSV header, in field order) and access by name.
macro_rules! metrics_row {
    ($(#[doc = $doc:literal] $field:ident),* $(,)?) => {
        /// One row of metrics.csv; None is an empty cell.
        #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
        #[serde(default)] // a column an older log lacks is an empty cell
        pub struct Row {
            $(#[doc = $doc] pub $field: Option<f64>,)*
        }

        pub const COLUMNS: &[&str] = &[$(stringify!($field)),*];

        impl Row {
            /// The cell of `column` (a name in COLUMNS).
            pub fn get(&self, column: &str) -> Option<f64> {
                match column {
                    $(stringify!($field) => self.$field,)*
                    _ => None,
                }
            }

            /// Cells `other` fills replace this row's.
            fn merge(&mut self, other: &Row) {
                $(if other.$field.is_some() { self.$field = other.$field; })*
            }
        }
    };
}

metrics_row! {
    /// Optimiser updates done.
    step,
    /// AdamW's learning rate for this update.
    learning_rate,
    /// The gradients' global L2 norm before clipping (`optimizer.grad_clip_norm`).
    grad_norm,
    /// L_PlayFusion (eq. 5), or the baseline's loss.
    loss,
    /// The diffusion (or MSE) term alone.
    action_loss,
    /// U-Net VQ: codebook loss, commitment loss, perplexity, share of codes used.
    unet_codebook_loss,
    /// As above.
    unet_commitment_loss,
    /// As above.
    unet_perplexity,
    /// As above.
    unet_fraction_used,
    /// Language VQ: codebook loss, commitment loss, perplexity, share of codes used.
    language_codebook_loss,
    /// As above.
    language_commitment_loss,
    /// As above.
    language_perplexity,
    /// As above.
    language_fraction_used,
    /// Training throughput over the last log window.
    samples_per_s,
    /// Held-out diffusion (or MSE) loss of the EMA weights.
    val_action_loss,
    /// Held-out open-loop RMS error of the whole chunk (H), rad.
    val_action_rmse_rad,
    /// The same over the executed part (T_a), rad.
    val_executed_rmse_rad,
    /// A consistency student's held-out gap to its teacher at its served steps (val_action_loss: 1 step).
    val_teacher_gap_served,
}

pub struct MetricsLog {
    pub csv: PathBuf,
    pub png: PathBuf,
    rows: Vec<Row>,
}

fn read_rows(path: &Path) -> Vec<Row> {
    // A row that does not parse (a file from another version) is skipped, as is a missing file.
    csv::Reader::from_path(path).map(|mut r| r.deserialize().filter_map(Result::ok).collect()).unwrap_or_default()
}

/// `rows` as CSV (with the header line first when `header`).
fn write_rows(rows: &[Row], header: bool) -> csv::Result<Vec<u8>> {
    let mut w = csv::WriterBuilder::new().has_headers(header).from_writer(Vec::new());
    if header && rows.is_empty() {
        w.write_record(COLUMNS)?;
    }
    for r in rows {
        w.serialize(r)?;
    }
    w.into_inner().map_err(|e| csv::Error::from(e.into_error()))
}

impl MetricsLog {
    /// Opens `dir/metrics.csv`, keeping rows up to `resume_step` (rows logged after the last saved
    /// state are dropped, so a resumed run's log has no duplicates); a fresh run starts empty.
    pub fn open(dir: &Path, resume_step: Option<i64>) -> std::io::Result<Self> {
        let csv = dir.join("metrics.csv");
        let rows = match resume_step {
            Some(step) => read_rows(&csv).into_iter().filter(|r| r.step.is_some_and(|s| s as i64 <= step)).collect(),
            None => Vec::new(),
        };
        let log = Self { csv, png: dir.join("training.png"), rows };
        log.rewrite()?;
        Ok(log)
    }

    /// Rewrites the whole file atomically (rows are appended afterwards).
    fn rewrite(&self) -> std::io::Result<()> {
        crate::util::durable::write(&self.csv, write_rows(&self.rows, true)?)
    }

    /// Appends a row (merging it into the last one when both are for the same step).
    pub fn push(&mut self, row: Row) -> std::io::Result<()> {
        if let Some(last) = self.rows.last_mut().filter(|l| l.step == row.step) {
            last.merge(&row);
            return self.rewrite();
        }
        self.rows.push(row);
        let bytes = write_rows(std::slice::from_ref(&row), false)?;
        std::io::Write::write_all(&mut std::fs::OpenOptions::new().append(true).open(&self.csv)?, &bytes)
    }

    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    fn series(&self, column: &str, label: &str, colour: usize) -> Series {
        debug_assert!(COLUMNS.contains(&column), "{column} is not a metrics column");
        let points = self.rows.iter().filter_map(|r| Some((r.step?, r.get(column)?))).filter(|(_, y)| y.is_finite()).collect();
        Series { label: label.into(), points, colour, dashed: false }
    }

    pub fn plot(&self) -> Result<(), PlotError> {
        let panel =
            |title: &str, y: &str, series: Vec<Series>| Panel { title: title.into(), x_label: "step".into(), y_label: y.into(), series };
        let panels = vec![
            panel(
                "loss terms",
                "loss",
                vec![
                    self.series("loss", "total", 0),
                    self.series("action_loss", "action (diffusion or MSE)", 1),
                    self.series("unet_codebook_loss", "U-Net codebook", 2),
                    self.series("language_codebook_loss", "language codebook", 3),
                ],
            ),
            panel("learning rate", "lr", vec![self.series("learning_rate", "AdamW", 0)]),
            panel("gradient norm (before clipping)", "global L2 norm", vec![self.series("grad_norm", "all variables", 0)]),
            panel(
                "codebook perplexity",
                "perplexity",
                vec![self.series("unet_perplexity", "U-Net VQ", 0), self.series("language_perplexity", "language VQ", 1)],
            ),
            panel(
                "fraction of codes used",
                "fraction",
                vec![self.series("unet_fraction_used", "U-Net VQ", 0), self.series("language_fraction_used", "language VQ", 1)],
            ),
            panel(
                "held-out action loss",
                "loss",
                vec![
                    self.series("val_action_loss", "validation", 0),
                    self.series("val_teacher_gap_served", "student at its served steps", 1),
                ],
            ),
            panel(
                "held-out open-loop error",
                "RMS (rad)",
                vec![self.series("val_action_rmse_rad", "chunk (H)", 0), self.series("val_executed_rmse_rad", "executed (T_a)", 1)],
            ),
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
            log.push(Row { step: Some(s), loss: Some(1.0 / (s + 1.0)), ..Row::default() }).unwrap();
        }
        log.push(Row { step: Some(20.0), val_action_rmse_rad: Some(0.5), ..Row::default() }).unwrap();
        assert_eq!(log.rows()[2].loss, Some(1.0 / 21.0), "the validation row merged into its step's row");
        assert_eq!(log.rows()[2].val_action_rmse_rad, Some(0.5));
        let reopened = MetricsLog::open(dir.path(), Some(10)).unwrap();
        assert_eq!(reopened.rows().len(), 2);
        let all = MetricsLog::open(dir.path(), Some(100));
        assert!(all.unwrap().rows().len() == 2, "the reopen at step 10 rewrote the file");
        let text = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        assert_eq!(text.lines().next().unwrap(), COLUMNS.join(","));
    }

    #[test]
    fn a_log_written_before_a_column_existed_resumes_with_that_cell_empty() {
        let dir = tempfile::tempdir().unwrap();
        let older: Vec<&str> = COLUMNS.iter().copied().filter(|c| *c != "val_teacher_gap_served").collect();
        let row: Vec<String> = older.iter().map(|c| if *c == "step" { "10".into() } else { String::new() }).collect();
        std::fs::write(dir.path().join("metrics.csv"), format!("{}\n{}\n", older.join(","), row.join(","))).unwrap();
        let log = MetricsLog::open(dir.path(), Some(10)).unwrap();
        assert_eq!(log.rows().len(), 1, "the row is kept, not skipped");
        assert_eq!((log.rows()[0].step, log.rows()[0].val_teacher_gap_served), (Some(10.0), None));
    }
}
