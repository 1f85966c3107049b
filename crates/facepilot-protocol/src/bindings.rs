//! Binding profiles: which gesture sends which command, and how a gesture becomes an event
//! (thresholds, voting, tap/hold, cool-down). TOML, user-editable; the default is DESIGN §2.
//!
//! ```toml
//! name = "default"
//! classes = ["neutral", "smile", …]      # optional: the recognizer's classes, in logit order
//!
//! [bindings]                              # gesture = command (several may share one); absent: DESIGN §2's
//! smile = "FWD"
//!
//! [events]
//! threshold = 0.7                         # probability a gesture needs (per-gesture below)
//! votes = 3                               # … in at least `votes` of the last `window` frames
//! window = 5
//! cooldown_ms = 400                       # no repeat of the same gesture's event within this
//! face_lost_ms = 300                      # no face this long → STOP
//! release = 0.9                           # a tap goes on while top at this share of its threshold
//!
//! [thresholds]
//! wink = 0.8
//!
//! [triggers]                              # "tap" (once per gesture) or "hold" (repeat while held)
//! smile = "tap"
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use facepilot_gestures::CLASSES;

use crate::command::Command;

/// DESIGN §2's default command of each gesture, in the order of [`CLASSES`] (`neutral` sends
/// none).
pub const DEFAULT_COMMANDS: [Option<Command>; CLASSES.len()] = [
    None,
    Some(Command::Forward),
    Some(Command::Backward),
    Some(Command::IncreaseSpeed),
    Some(Command::TurnLeft),
    Some(Command::TurnRight),
    Some(Command::Arm),
    Some(Command::Disarm),
    Some(Command::Pick),
    Some(Command::Drop),
    Some(Command::RotateCamera),
];

/// When a recognised gesture fires.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// Once when the gesture starts; again only after it ended (and the cool-down).
    #[default]
    Tap,
    /// Repeatedly while the gesture is held, every cool-down.
    Hold,
}

/// How probabilities become events.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EventSettings {
    /// Probability a gesture needs, unless `thresholds` says otherwise.
    pub threshold: f32,
    /// Frames (of the last `window`) whose top class must be the gesture.
    pub votes: usize,
    /// Voting window, frames.
    pub window: usize,
    /// Minimum time between two events of the same gesture, ms.
    pub cooldown_ms: u64,
    /// No face for this long → `STOP` (DESIGN: 300 ms).
    pub face_lost_ms: u64,
    /// How long a gesture named in `[supersede]` waits for the gesture that supersedes it, ms.
    pub confirm_ms: u64,
    /// A tap under way goes on while it is the top class at this share of its threshold or
    /// more in a frame of the window (default 0.9): a gesture whose probability wavers just
    /// under its threshold mid-way is one gesture, not two; 1 ends it where its votes end.
    pub release: f32,
}

impl Default for EventSettings {
    fn default() -> Self {
        Self { threshold: 0.7, votes: 3, window: 5, cooldown_ms: 400, face_lost_ms: 300, confirm_ms: 400, release: 0.9 }
    }
}

/// A binding profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// A name for people.
    #[serde(default = "default_name")]
    pub name: String,
    /// The recognizer's classes in logit order; DESIGN §2's when absent.
    #[serde(default = "default_classes")]
    pub classes: Vec<String>,
    /// Gesture → command; DESIGN §2's (for the gestures in `classes`) when the table is absent,
    /// so a profile that only sets thresholds still drives the robot. An empty table binds none.
    #[serde(default = "default_bindings")]
    pub bindings: BTreeMap<String, Command>,
    /// Event settings.
    #[serde(default)]
    pub events: EventSettings,
    /// Per-gesture probability thresholds.
    #[serde(default)]
    pub thresholds: BTreeMap<String, f32>,
    /// Per-gesture triggers (default tap).
    #[serde(default)]
    pub triggers: BTreeMap<String, Trigger>,
    /// Gesture → the gesture whose start looks like it (a wink starts as a one-eye blink): the
    /// first waits `events.confirm_ms` and is dropped if the second fires meanwhile (or was under
    /// way within that long before: the end of a wink looks like a blink too).
    #[serde(default = "default_supersede")]
    pub supersede: BTreeMap<String, String>,
}

fn default_supersede() -> BTreeMap<String, String> {
    BTreeMap::from([("blink_left".to_string(), "wink".to_string())])
}

fn default_bindings() -> BTreeMap<String, Command> {
    CLASSES.iter().zip(DEFAULT_COMMANDS).filter_map(|(g, c)| c.map(|c| (g.to_string(), c))).collect()
}

fn default_name() -> String {
    "default".into()
}

fn default_classes() -> Vec<String> {
    CLASSES.iter().map(|g| g.to_string()).collect()
}

/// A profile that cannot be used, naming what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// Unreadable file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML, or a value of the wrong type, or an unknown command.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// What the parser said (it names the key and line).
        message: String,
    },
    /// A semantic problem.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

impl Default for Profile {
    fn default() -> Self {
        Self {
            name: default_name(),
            classes: default_classes(),
            bindings: default_bindings(),
            events: EventSettings::default(),
            thresholds: BTreeMap::new(),
            triggers: BTreeMap::from([("smile".to_string(), Trigger::Tap), ("frown".to_string(), Trigger::Tap)]),
            supersede: default_supersede(),
        }
    }
}

impl Profile {
    /// Reads and checks a TOML profile.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Io { path: p.clone(), source })?;
        Self::parse(&text, &p)
    }

    /// Parses and checks TOML text (`origin` names it in errors).
    pub fn parse(text: &str, origin: &str) -> Result<Self, ProfileError> {
        let mut profile: Profile = toml::from_str(text).map_err(|e| ProfileError::Parse {
            path: origin.to_string(),
            message: e.to_string().replace(
                "unknown variant",
                "unknown command (or value); expected one of FWD BWD IS LT RT ARM DIS PCK DRP RC STOP:",
            ),
        })?;
        // The defaults of absent tables cover only the gestures this profile has.
        let table = toml::from_str::<toml::Table>(text).unwrap_or_default();
        let has = |key| table.contains_key(key);
        let classes = profile.classes.clone();
        if !has("bindings") {
            profile.bindings.retain(|g, _| classes.contains(g));
        }
        if !has("supersede") {
            profile.supersede.retain(|a, b| classes.contains(a) && classes.contains(b));
        }
        profile.check().map_err(|message| ProfileError::Invalid { path: origin.to_string(), message })?;
        Ok(profile)
    }

    /// The profile as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks gesture names against the classes, thresholds and event settings.
    pub fn check(&self) -> Result<(), String> {
        let known = |g: &str| self.classes.iter().any(|c| c == g);
        let names = self.classes.join(", ");
        for (table, keys) in [
            ("bindings", self.bindings.keys().collect::<Vec<_>>()),
            ("thresholds", self.thresholds.keys().collect()),
            ("triggers", self.triggers.keys().collect()),
            ("supersede", self.supersede.iter().flat_map(|(a, b)| [a, b]).collect()),
        ] {
            if let Some(g) = keys.into_iter().find(|g| !known(g)) {
                return Err(format!("[{table}] names unknown gesture `{g}` (classes: {names})"));
            }
        }
        if self.bindings.contains_key("neutral") {
            return Err("[bindings] binds `neutral`: neutral behaviour must never send a command".into());
        }
        for (g, &t) in &self.thresholds {
            if !(0.0..=1.0).contains(&t) {
                return Err(format!("[thresholds] {g} = {t} is not a probability in [0, 1]"));
            }
        }
        let e = &self.events;
        if !(0.0..=1.0).contains(&e.threshold) {
            return Err(format!("[events] threshold = {} is not a probability in [0, 1]", e.threshold));
        }
        if e.window == 0 || e.votes == 0 || e.votes > e.window {
            return Err(format!("[events] votes = {} must be between 1 and window = {}", e.votes, e.window));
        }
        if !(e.release > 0.0 && e.release <= 1.0) {
            return Err(format!("[events] release = {} is not a share of the threshold in (0, 1]", e.release));
        }
        Ok(())
    }

    /// The command a gesture sends, if any.
    pub fn command(&self, gesture: &str) -> Option<Command> {
        self.bindings.get(gesture).copied()
    }

    /// The probability a gesture needs.
    pub fn threshold(&self, gesture: &str) -> f32 {
        self.thresholds.get(gesture).copied().unwrap_or(self.events.threshold)
    }

    /// How a gesture triggers.
    pub fn trigger(&self, gesture: &str) -> Trigger {
        self.triggers.get(gesture).copied().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_design_section_2_and_round_trips() {
        let p = Profile::default();
        assert_eq!(p.command("smile"), Some(Command::Forward));
        assert_eq!(p.command("head_tilt"), Some(Command::RotateCamera));
        assert_eq!(p.command("neutral"), None);
        let again = Profile::parse(&p.to_toml(), "x").unwrap();
        assert_eq!(again, p);
    }

    #[test]
    fn a_profile_without_bindings_keeps_the_default_ones() {
        let p = Profile::parse("[thresholds]\nsmile = 0.6\n", "x").unwrap();
        assert_eq!(p.command("smile"), Some(Command::Forward));
        assert_eq!(p.bindings, Profile::default().bindings);
        assert_eq!(p.threshold("smile"), 0.6);
        // … for the gestures the profile has; an empty table binds nothing.
        let p = Profile::parse("classes = [\"neutral\", \"smile\", \"nod\"]\n", "x").unwrap();
        assert_eq!(p.bindings.len(), 1);
        assert!(Profile::parse("[bindings]\n", "x").unwrap().bindings.is_empty());
    }

    #[test]
    fn several_gestures_may_share_a_command() {
        let p = Profile::parse("[bindings]\nsmile = \"FWD\"\nraise_eyebrows = \"FWD\"\n", "x").unwrap();
        assert_eq!(p.command("raise_eyebrows"), Some(Command::Forward));
    }

    #[test]
    fn bad_profiles_name_the_problem() {
        let e = Profile::parse("[bindings]\nsneeze = \"FWD\"\n", "p.toml").unwrap_err().to_string();
        assert!(e.contains("unknown gesture `sneeze`"), "{e}");
        let e = Profile::parse("[bindings]\nsmile = \"JUMP\"\n", "p.toml").unwrap_err().to_string();
        assert!(e.contains("JUMP") && e.contains("unknown command"), "{e}");
        let e = Profile::parse("[bindings]\nneutral = \"FWD\"\n", "p.toml").unwrap_err().to_string();
        assert!(e.contains("neutral"), "{e}");
        let e = Profile::parse("[events]\nvotes = 9\nwindow = 3\n", "p.toml").unwrap_err().to_string();
        assert!(e.contains("votes"), "{e}");
        let e = Profile::parse("[events]\nrelease = 0\n", "p.toml").unwrap_err().to_string();
        assert!(e.contains("release = 0"), "{e}");
        let e = Profile::parse("[bindings\n", "p.toml").unwrap_err().to_string();
        assert!(e.contains("p.toml"), "{e}");
    }
}
