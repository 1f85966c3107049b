//! A run's per-epoch figures: `metrics.csv`, written after every epoch and read back for the
//! curves of `eval`.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError, file_err};

/// One epoch's figures (a row of `metrics.csv`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpochRecord {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Training accuracy (on augmented windows).
    pub train_acc: f64,
    /// Validation loss.
    pub val_loss: f64,
    /// Validation accuracy.
    pub val_acc: f64,
    /// Learning rate of the epoch.
    pub lr: f64,
    /// Wall time of the epoch, seconds.
    pub seconds: f64,
}

pub(crate) fn write_metrics(path: &Path, history: &[EpochRecord]) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(file_err(path))?);
    writeln!(f, "epoch,train_loss,train_acc,val_loss,val_acc,lr,seconds").map_err(file_err(path))?;
    for r in history {
        writeln!(
            f,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6e},{:.2}",
            r.epoch, r.train_loss, r.train_acc, r.val_loss, r.val_acc, r.lr, r.seconds
        )
        .map_err(file_err(path))?;
    }
    f.flush().map_err(file_err(path))
}

/// Reads a run's `metrics.csv` (for the curves of `eval`).
pub fn read_metrics(path: &Path) -> Result<Vec<EpochRecord>> {
    let text = std::fs::read_to_string(path).map_err(file_err(path))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| TrainError::File { path: path.to_path_buf(), message: format!("line {}: {e}", i + 1) })?;
        if v.len() != 7 {
            return Err(TrainError::File {
                path: path.to_path_buf(),
                message: format!("line {}: expected 7 columns, got {}", i + 1, v.len()),
            });
        }
        out.push(EpochRecord {
            epoch: v[0] as usize,
            train_loss: v[1],
            train_acc: v[2],
            val_loss: v[3],
            val_acc: v[4],
            lr: v[5],
            seconds: v[6],
        });
    }
    Ok(out)
}
