//! Splits for a run: k-fold cross-validation (stratified or by subject) and the inner
//! validation hold-out that early stopping watches, so a test fold never steers training;
//! [`cross_validate`] trains and tests every fold.

use std::path::Path;

use facepilot_data::split::{self, Fold};
use facepilot_model::GbaConfig;
use facepilot_model::engine::FastGba;
use facepilot_model::infer::Readout;
use serde::Serialize;

use crate::clips::{ClipSet, Sampling};
use crate::error::{Result, TrainError, file_err};
use crate::eval::Evaluation;
use crate::predict::predict_windows;
use crate::train::{Init, Progress, RunData, TrainOptions, train_run};

/// How clips are divided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitKind {
    /// No subject in two parts (needs `subjects.csv`).
    Subject,
    /// Each class spread evenly.
    Stratified,
}

/// `k` folds over the clips `idx` of `set` (indices into `set`).
pub fn folds(set: &ClipSet, idx: &[usize], kind: SplitKind, k: usize, seed: u64) -> Result<Vec<Fold>> {
    let sub: Vec<usize> = idx.iter().map(|&i| set.clips[i].label).collect();
    let folds = match kind {
        SplitKind::Stratified => split::stratified(&sub, k, seed),
        SplitKind::Subject => {
            let subjects: Vec<Option<String>> = idx.iter().map(|&i| set.clips[i].subject.clone()).collect();
            split::by_subject(&subjects, k, seed)
        }
    }
    .map_err(TrainError::Data)?;
    let map = |v: Vec<usize>| v.into_iter().map(|j| idx[j]).collect();
    Ok(folds.into_iter().map(|f| Fold { train: map(f.train), test: map(f.test) }).collect())
}

/// Splits `idx` into (train, validation) with about one part in `parts` held out.
pub fn holdout(
    set: &ClipSet,
    idx: &[usize],
    kind: SplitKind,
    parts: usize,
    seed: u64,
) -> Result<(Vec<usize>, Vec<usize>)> {
    let f = folds(set, idx, kind, parts, seed ^ 0x5eed)?;
    let first = f.into_iter().next().ok_or_else(|| TrainError::Data("no clips to split".into()))?;
    Ok((first.train, first.test))
}

/// One fold's figures (a row of `cv.json`; fields in the file's order).
#[derive(Debug, Clone, Serialize)]
pub struct FoldResult {
    /// Test accuracy.
    pub accuracy: f64,
    /// The training run's best epoch.
    pub best_epoch: usize,
    /// 1-based fold number.
    pub fold: usize,
    /// Test macro F1.
    pub macro_f1: f64,
    /// The class with the lowest test recall, and that recall.
    pub min_recall: (String, f64),
    /// Seconds of training.
    pub seconds: f64,
    /// Clips tested.
    pub test_clips: usize,
    /// Clips trained on.
    pub train_clips: usize,
    /// Training throughput.
    pub train_clips_per_s: f64,
    /// Clips early stopping watched.
    pub val_clips: usize,
}

/// A whole cross-validation (`cv.json`; fields in the file's order).
#[derive(Debug, Clone, Serialize)]
pub struct CvSummary {
    /// Mean test accuracy over the folds.
    pub accuracy_mean: f64,
    /// Its sample standard deviation.
    pub accuracy_std: f64,
    /// Every fold.
    pub folds: Vec<FoldResult>,
    /// Mean macro F1.
    pub macro_f1_mean: f64,
    /// Its sample standard deviation.
    pub macro_f1_std: f64,
    /// How the folds were split.
    pub split: SplitKind,
}

/// `k`-fold cross-validation of `config` on `set`: each fold trains in `out/fold_<n>` (early
/// stopping on a hold-out of its training clips), then is tested on its test fold, whose
/// report goes to `out/fold_<n>/report.md`. `progress` hears each run's progress with its
/// 0-based fold, `fold_done` each fold's figures.
#[allow(clippy::too_many_arguments)]
pub fn cross_validate(
    set: &ClipSet,
    config: &GbaConfig,
    opts: &TrainOptions,
    kind: SplitKind,
    k: usize,
    out: &Path,
    init: &Init,
    progress: &mut dyn FnMut(usize, Progress),
    fold_done: &mut dyn FnMut(&FoldResult),
) -> Result<CvSummary> {
    let all: Vec<usize> = (0..set.clips.len()).collect();
    let sampling = Sampling { frames: config.frames, stride: config.frame_stride };
    let mut rows = Vec::new();
    for (f, fold) in folds(set, &all, kind, k, opts.seed)?.iter().enumerate() {
        let dir = out.join(format!("fold_{}", f + 1));
        let (train, val) = holdout(set, &fold.train, kind, 5, opts.seed + f as u64)?;
        let data = RunData { set, train: &train, val_set: set, val: &val };
        let run = train_run(data, config, opts, &dir, init.clone(), &mut |p| progress(f, p))?;
        let logits = predict_windows(&FastGba::new(&run.best), set, sampling, &fold.test, 16, &Readout::default());
        let e = Evaluation::compute(set, &fold.test, &logits);
        let report = dir.join("report.md");
        std::fs::write(&report, e.markdown()).map_err(file_err(&report))?;
        let row = FoldResult {
            accuracy: e.accuracy,
            best_epoch: run.state.best_epoch,
            fold: f + 1,
            macro_f1: e.macro_f1,
            min_recall: e.min_recall.clone(),
            seconds: run.seconds,
            test_clips: fold.test.len(),
            train_clips: train.len(),
            train_clips_per_s: run.clips_per_s,
            val_clips: val.len(),
        };
        fold_done(&row);
        rows.push(row);
    }
    let (accuracy_mean, accuracy_std) = mean_std(&rows.iter().map(|r| r.accuracy).collect::<Vec<_>>());
    let (macro_f1_mean, macro_f1_std) = mean_std(&rows.iter().map(|r| r.macro_f1).collect::<Vec<_>>());
    Ok(CvSummary { accuracy_mean, accuracy_std, folds: rows, macro_f1_mean, macro_f1_std, split: kind })
}

/// Mean and (sample) standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    let v = if xs.len() > 1 { xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64 } else { 0.0 };
    (m, v.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clips::Clip;

    #[test]
    fn subject_folds_and_holdouts_never_share_a_subject() {
        let clips = (0..60)
            .map(|i| Clip {
                label: i % 3,
                clip_id: format!("c{i}"),
                subject: Some(format!("s{}", i / 6)),
                condition: None,
                apex: None,
                active: None,
                frames: vec![],
            })
            .collect();
        let set = ClipSet { classes: vec!["a".into(), "b".into(), "c".into()], size: 8, clips, skipped: vec![] };
        let all: Vec<usize> = (0..60).collect();
        let subj = |v: &[usize]| {
            v.iter().map(|&i| set.clips[i].subject.clone().unwrap()).collect::<std::collections::BTreeSet<_>>()
        };
        for f in folds(&set, &all, SplitKind::Subject, 5, 3).unwrap() {
            assert!(subj(&f.train).is_disjoint(&subj(&f.test)));
            assert_eq!(f.train.len() + f.test.len(), 60);
            let (tr, va) = holdout(&set, &f.train, SplitKind::Subject, 4, 1).unwrap();
            assert!(subj(&tr).is_disjoint(&subj(&va)) && !va.is_empty());
            assert!(subj(&va).is_disjoint(&subj(&f.test)));
        }
        let (m, s) = mean_std(&[1.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (s - 2f64.sqrt()).abs() < 1e-12);
    }
}
