//! Cross-validation splits: stratified k-fold (the paper's 5-fold, 80/20) and
//! subject-independent k-fold (no subject in both train and test).

use std::collections::BTreeMap;

use crate::rng::Rng;

/// One fold: indices of the training clips and of the test clips.
#[derive(Debug, Clone, PartialEq)]
pub struct Fold {
    /// Training clip indices.
    pub train: Vec<usize>,
    /// Test clip indices.
    pub test: Vec<usize>,
}

fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        v.swap(i, rng.below(i + 1));
    }
}

fn folds_from(assign: &[usize], k: usize) -> Vec<Fold> {
    (0..k)
        .map(|f| Fold {
            train: (0..assign.len()).filter(|&i| assign[i] != f).collect(),
            test: (0..assign.len()).filter(|&i| assign[i] == f).collect(),
        })
        .collect()
}

/// k folds with each class spread evenly over them.
pub fn stratified(labels: &[usize], k: usize, seed: u64) -> Result<Vec<Fold>, String> {
    if k < 2 {
        return Err(format!("k = {k}: need at least 2 folds"));
    }
    let mut by_class: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, &l) in labels.iter().enumerate() {
        by_class.entry(l).or_default().push(i);
    }
    let mut rng = Rng::new(seed);
    let mut assign = vec![0; labels.len()];
    let mut next = 0;
    for idx in by_class.values_mut() {
        shuffle(idx, &mut rng);
        for &i in idx.iter() {
            assign[i] = next % k;
            next += 1;
        }
    }
    Ok(folds_from(&assign, k))
}

/// k folds over subjects: every clip of a subject lands in the same fold.
pub fn by_subject(subjects: &[Option<String>], k: usize, seed: u64) -> Result<Vec<Fold>, String> {
    if k < 2 {
        return Err(format!("k = {k}: need at least 2 folds"));
    }
    if let Some(i) = subjects.iter().position(Option::is_none) {
        return Err(format!("clip {i} has no subject (add it to subjects.csv) for a subject-independent split"));
    }
    let mut ids: Vec<&str> = subjects.iter().flatten().map(String::as_str).collect();
    ids.sort();
    ids.dedup();
    if ids.len() < k {
        return Err(format!("{} subjects cannot make {k} subject-independent folds", ids.len()));
    }
    let mut rng = Rng::new(seed);
    shuffle(&mut ids, &mut rng);
    let fold_of: BTreeMap<&str, usize> = ids.iter().enumerate().map(|(i, s)| (*s, i % k)).collect();
    let assign: Vec<usize> = subjects.iter().map(|s| fold_of[s.as_deref().unwrap_or_default()]).collect();
    Ok(folds_from(&assign, k))
}
