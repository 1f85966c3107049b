//! Evaluation: accuracy, per-class precision/recall/F1 (the paper's Table 5), the confusion
//! matrix, accuracy per subject and per lighting condition, and how often `neutral` clips were
//! taken for a gesture (those would be commands nobody asked for).

use std::collections::BTreeMap;

use facepilot_model::infer::{argmax, softmax_row};
use serde::Serialize;

use crate::clips::ClipSet;

/// Precision, recall, F1 and support of one class.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ClassScore {
    /// TP / predicted.
    pub precision: f64,
    /// TP / actual.
    pub recall: f64,
    /// Harmonic mean of the two.
    pub f1: f64,
    /// Clips of the class.
    pub support: usize,
}

/// Accuracy of a group of clips.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct GroupScore {
    /// Share correct.
    pub accuracy: f64,
    /// Clips.
    pub clips: usize,
}

/// A clip the model got wrong.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Mistake {
    /// The clip's id (its folder name).
    pub clip_id: String,
    /// Its subject, where known.
    pub subject: Option<String>,
    /// Its class.
    pub truth: String,
    /// The class the model chose.
    pub predicted: String,
    /// The chosen class's softmax probability, 0–1.
    pub confidence: f64,
}

/// An evaluation report.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Share of clips classified correctly, 0–1.
    pub accuracy: f64,
    /// Clips evaluated.
    pub clips: usize,
    /// Class names, in label order.
    pub classes: Vec<String>,
    /// Class name → scores.
    pub per_class: BTreeMap<String, ClassScore>,
    /// Macro-averaged F1.
    pub macro_f1: f64,
    /// Mean cross-entropy of the true class (nats): unlike accuracy it also sees how sure the
    /// model was, so it tells apart two models that get the same clips right.
    pub log_loss: f64,
    /// `confusion[true][predicted]`.
    pub confusion: Vec<Vec<usize>>,
    /// Share of `neutral` clips predicted as a gesture (absent without a `neutral` class).
    pub neutral_as_gesture: Option<f64>,
    /// Subject → accuracy.
    pub per_subject: BTreeMap<String, GroupScore>,
    /// Lighting condition → accuracy (synthetic data).
    pub per_condition: BTreeMap<String, GroupScore>,
    /// The lowest per-class recall and its class.
    pub min_recall: (String, f64),
    /// Every clip classified wrongly, in the order evaluated: which ones, to look at.
    pub mistakes: Vec<Mistake>,
}

/// Wrong clips listed in the Markdown report (all of them are in the JSON).
const MISTAKES_SHOWN: usize = 40;

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

impl Evaluation {
    /// Scores `logits` (`[clips of idx, K]`, row-major) of the clips `idx` of `set`.
    pub fn compute(set: &ClipSet, idx: &[usize], logits: &[f32]) -> Self {
        let k = set.classes.len();
        let mut confusion = vec![vec![0usize; k]; k];
        let mut subjects: BTreeMap<String, (usize, usize)> = BTreeMap::new();
        let mut conditions: BTreeMap<String, (usize, usize)> = BTreeMap::new();
        let mut correct = 0;
        let mut mistakes = Vec::new();
        let mut loss_sum = 0.0f64;
        for (&i, row) in idx.iter().zip(logits.chunks_exact(k)) {
            let clip = &set.clips[i];
            let p = argmax(row);
            let probabilities = softmax_row(row);
            // Floored: a true class whose probability underflows to 0 (the model sure of another)
            // would make the mean infinite.
            loss_sum -= (probabilities[clip.label] as f64).max(1e-12).ln();
            confusion[clip.label][p] += 1;
            let ok = (p == clip.label) as usize;
            correct += ok;
            if ok == 0 {
                mistakes.push(Mistake {
                    clip_id: clip.clip_id.clone(),
                    subject: clip.subject.clone(),
                    truth: set.classes[clip.label].clone(),
                    predicted: set.classes[p].clone(),
                    confidence: probabilities[p] as f64,
                });
            }
            if let Some(s) = &clip.subject {
                let e = subjects.entry(s.clone()).or_default();
                e.0 += ok;
                e.1 += 1;
            }
            if let Some(c) = &clip.condition {
                let e = conditions.entry(c.clone()).or_default();
                e.0 += ok;
                e.1 += 1;
            }
        }
        let mut per_class = BTreeMap::new();
        let mut f1_sum = 0.0;
        let mut min_recall = (String::new(), f64::INFINITY);
        for (c, name) in set.classes.iter().enumerate() {
            let tp = confusion[c][c];
            let actual: usize = confusion[c].iter().sum();
            let predicted: usize = confusion.iter().map(|r| r[c]).sum();
            let (precision, recall) = (ratio(tp, predicted), ratio(tp, actual));
            let f1 = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
            f1_sum += f1;
            if actual > 0 && recall < min_recall.1 {
                min_recall = (name.clone(), recall);
            }
            per_class.insert(name.clone(), ClassScore { precision, recall, f1, support: actual });
        }
        let neutral_as_gesture = set.classes.iter().position(|c| c == "neutral").map(|n| {
            let row = &confusion[n];
            let total: usize = row.iter().sum();
            ratio(total - row[n], total)
        });
        let group = |m: BTreeMap<String, (usize, usize)>| {
            m.into_iter().map(|(k, (ok, n))| (k, GroupScore { accuracy: ratio(ok, n), clips: n })).collect()
        };
        Self {
            accuracy: ratio(correct, idx.len()),
            clips: idx.len(),
            classes: set.classes.clone(),
            per_class,
            macro_f1: f1_sum / k.max(1) as f64,
            log_loss: if idx.is_empty() { 0.0 } else { loss_sum / idx.len() as f64 },
            confusion,
            neutral_as_gesture,
            per_subject: group(subjects),
            per_condition: group(conditions),
            min_recall,
            mistakes,
        }
    }

    /// The report as Markdown: the per-class table (the paper's Table 5 layout), then the
    /// breakdowns.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "Accuracy **{:.2}%** over {} clips · macro F1 {:.4} · log loss {:.4}",
            self.accuracy * 100.0,
            self.clips,
            self.macro_f1,
            self.log_loss
        ));
        if let Some(n) = self.neutral_as_gesture {
            s.push_str(&format!(" · neutral taken for a gesture {:.2}%", n * 100.0));
        }
        s.push_str("\n\n| Class | Precision | Recall | F1-score | Support |\n|---|---:|---:|---:|---:|\n");
        for name in &self.classes {
            let c = &self.per_class[name];
            s.push_str(&format!("| {name} | {:.4} | {:.4} | {:.4} | {} |\n", c.precision, c.recall, c.f1, c.support));
        }
        if !self.per_condition.is_empty() {
            s.push_str("\n| Lighting | Accuracy | Clips |\n|---|---:|---:|\n");
            for (k, g) in &self.per_condition {
                s.push_str(&format!("| {k} | {:.2}% | {} |\n", g.accuracy * 100.0, g.clips));
            }
        }
        if !self.per_subject.is_empty() {
            let worst = self.per_subject.iter().min_by(|a, b| a.1.accuracy.total_cmp(&b.1.accuracy));
            s.push_str(&format!("\n{} subjects", self.per_subject.len()));
            if let Some((k, g)) = worst {
                s.push_str(&format!("; the hardest, {k}: {:.2}% of {} clips", g.accuracy * 100.0, g.clips));
            }
            s.push('\n');
        }
        if !self.mistakes.is_empty() {
            s.push_str("\n| Wrong clip | Subject | True | Predicted | Confidence |\n|---|---|---|---|---:|\n");
            for m in self.mistakes.iter().take(MISTAKES_SHOWN) {
                let subject = m.subject.as_deref().unwrap_or("-");
                s.push_str(&format!(
                    "| {} | {subject} | {} | {} | {:.2} |\n",
                    m.clip_id, m.truth, m.predicted, m.confidence
                ));
            }
            if self.mistakes.len() > MISTAKES_SHOWN {
                s.push_str(&format!("\n… and {} more in report.json\n", self.mistakes.len() - MISTAKES_SHOWN));
            }
        }
        s
    }

    /// The confusion matrix as CSV (rows = true class, columns = predicted).
    pub fn confusion_csv(&self) -> String {
        let mut s = format!("true\\predicted,{}\n", self.classes.join(","));
        for (name, row) in self.classes.iter().zip(&self.confusion) {
            let cells: Vec<String> = row.iter().map(|v| v.to_string()).collect();
            s.push_str(&format!("{name},{}\n", cells.join(",")));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clips::Clip;

    #[test]
    fn scores_follow_the_confusion_matrix() {
        let clip = |label, subject: &str| Clip {
            label,
            clip_id: String::new(),
            subject: Some(subject.into()),
            condition: Some("dim".into()),
            apex: None,
            active: None,
            frames: vec![],
        };
        let set = ClipSet {
            classes: vec!["neutral".into(), "smile".into()],
            size: 8,
            clips: vec![clip(0, "a"), clip(0, "a"), clip(1, "b"), clip(1, "b")],
            skipped: vec![],
        };
        // Predictions: neutral, smile (wrong), smile, smile.
        let logits = [1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0];
        let e = Evaluation::compute(&set, &[0, 1, 2, 3], &logits);
        assert_eq!(e.confusion, vec![vec![1, 1], vec![0, 2]]);
        assert!((e.accuracy - 0.75).abs() < 1e-12);
        // Three clips with the true class at sigmoid(1), one at sigmoid(-1).
        let sure = (1.0 + (-1f64).exp()).ln();
        assert!((e.log_loss - (3.0 * sure + (1.0 + 1f64.exp()).ln()) / 4.0).abs() < 1e-6, "{}", e.log_loss);
        let smile = e.per_class["smile"];
        assert!((smile.precision - 2.0 / 3.0).abs() < 1e-12 && smile.recall == 1.0 && smile.support == 2);
        assert_eq!(e.neutral_as_gesture, Some(0.5));
        assert_eq!(e.per_subject["a"].accuracy, 0.5);
        assert_eq!(e.min_recall, ("neutral".to_string(), 0.5));
        assert!(e.confusion_csv().starts_with("true\\predicted,neutral,smile\nneutral,1,1\n"));
        assert!(e.markdown().contains("| smile | 0.6667 | 1.0000 | 0.8000 | 2 |"));
        // The one wrong clip, softmax([0, 1])[1] sure of its wrong answer.
        assert_eq!(e.mistakes.len(), 1);
        let m = &e.mistakes[0];
        assert_eq!((m.truth.as_str(), m.predicted.as_str(), m.subject.as_deref()), ("neutral", "smile", Some("a")));
        assert!((m.confidence - 1.0 / (1.0 + (-1f64).exp())).abs() < 1e-6);
        assert!(e.markdown().contains("| Wrong clip | Subject | True | Predicted | Confidence |"));
    }
}
