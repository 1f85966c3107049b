//! Splits for a run: k-fold cross-validation (stratified or by subject) and the inner
//! validation hold-out that early stopping watches, so a test fold never steers training.

use facepilot_data::split::{self, Fold};
use serde::Serialize;

use crate::clips::ClipSet;
use crate::error::{Result, TrainError};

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
