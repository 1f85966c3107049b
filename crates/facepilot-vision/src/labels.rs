//! Labels of a recording: `start_s end_s label` lines, seconds from its start, in order and
//! without overlaps; `#` starts a comment. A label is a gesture class, `other` (a face that
//! means none of the gestures: every command there is one the person did not mean) or `none`
//! (no face in view). The format of `../shared/realface/labels.txt`.

use std::fmt;
use std::path::Path;

/// What a labelled span holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Label {
    /// A gesture class (`neutral` included).
    Class(String),
    /// A face making none of the gestures.
    Other,
    /// No face in view.
    NoFace,
}

impl fmt::Display for Label {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Label::Class(c) => f.write_str(c),
            Label::Other => f.write_str("other"),
            Label::NoFace => f.write_str("none"),
        }
    }
}

/// One labelled span.
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// What it shows.
    pub label: Label,
}

/// A recording's labels, in time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Labels {
    /// The spans.
    pub spans: Vec<Span>,
}

/// A labels file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{origin}: {message}")]
pub struct LabelsError {
    /// The file (or "labels").
    pub origin: String,
    /// What is wrong, with its line.
    pub message: String,
}

impl Labels {
    /// Parses labels; `classes` are the names a label may use besides `other` and `none`.
    pub fn parse(text: &str, classes: &[String], origin: &str) -> Result<Self, LabelsError> {
        let err = |line: usize, message: String| LabelsError {
            origin: origin.into(),
            message: format!("line {line}: {message}"),
        };
        let mut spans: Vec<Span> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let n = i + 1;
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let parts: Vec<&str> = line.split_whitespace().collect();
            let [start, end, label] = parts[..] else {
                return Err(err(n, format!("expected `start_s end_s label`, got {line:?}")));
            };
            let time = |s: &str| s.parse::<f64>().ok().filter(|t| t.is_finite() && *t >= 0.0);
            let (Some(start_s), Some(end_s)) = (time(start), time(end)) else {
                return Err(err(n, format!("times must be seconds ≥ 0, got {start:?} and {end:?}")));
            };
            if end_s <= start_s {
                return Err(err(n, format!("the span ends ({end_s}) before it starts ({start_s})")));
            }
            if let Some(prev) = spans.last()
                && start_s < prev.end_s - 1e-9
            {
                return Err(err(n, format!("starts at {start_s}, before the last span ends ({})", prev.end_s)));
            }
            let label = match label {
                "other" => Label::Other,
                "none" => Label::NoFace,
                c if classes.iter().any(|k| k == c) => Label::Class(c.to_string()),
                c => {
                    return Err(err(
                        n,
                        format!("{c:?} is neither a class ({}) nor `other` or `none`", classes.join(", ")),
                    ));
                }
            };
            spans.push(Span { start_s, end_s, label });
        }
        if spans.is_empty() {
            return Err(LabelsError { origin: origin.into(), message: "no labelled span in it".into() });
        }
        Ok(Self { spans })
    }

    /// Reads a labels file.
    pub fn read(path: &Path, classes: &[String]) -> Result<Self, LabelsError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| LabelsError { origin: origin.clone(), message: e.to_string() })?;
        Self::parse(&text, classes, &origin)
    }

    /// The text of these labels (what [`Labels::parse`] reads back).
    pub fn to_text(&self) -> String {
        let mut s = String::from("# start_s end_s label\n");
        for sp in &self.spans {
            s.push_str(&format!("{} {} {}\n", sp.start_s, sp.end_s, sp.label));
        }
        s
    }

    /// The span at `t_s`, if any.
    pub fn at(&self, t_s: f64) -> Option<&Span> {
        self.spans.iter().find(|s| t_s >= s.start_s && t_s < s.end_s)
    }

    /// The end of the last span, s.
    pub fn end_s(&self) -> f64 {
        self.spans.last().map_or(0.0, |s| s.end_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> Vec<String> {
        ["neutral", "smile", "frown"].map(String::from).to_vec()
    }

    #[test]
    fn the_shared_format_round_trips() {
        let text = "# cry_laugh.mp4: start_s end_s label\n0.0 2.5 frown\n2.5 10.0 other\n\n10.0 11.0 neutral # rest\n11 16 smile\n20 21 none\n";
        let l = Labels::parse(text, &classes(), "t").unwrap();
        assert_eq!(l.spans.len(), 5);
        assert_eq!(l.spans[1].label, Label::Other);
        assert_eq!(l.spans[4].label, Label::NoFace);
        assert_eq!(l.at(12.0).map(|s| &s.label), Some(&Label::Class("smile".into())));
        assert_eq!(l.at(17.0), None);
        assert_eq!(Labels::parse(&l.to_text(), &classes(), "t").unwrap(), l);
    }

    #[test]
    fn bad_labels_name_their_line() {
        let e = |t: &str| Labels::parse(t, &classes(), "f.txt").unwrap_err().to_string();
        assert!(e("0 1 smile\n2 1 frown").contains("line 2: the span ends"), "{}", e("0 1 smile\n2 1 frown"));
        assert!(e("0 2 smile\n1 3 frown").contains("line 2: starts at 1, before"));
        assert!(e("0 1 grin").contains("\"grin\" is neither a class"));
        assert!(e("0 1").contains("expected `start_s end_s label`"));
        assert!(e("a 1 smile").contains("seconds"));
        assert!(e("# nothing\n").contains("no labelled span"));
    }
}
