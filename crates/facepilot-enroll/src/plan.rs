//! The prompts of an enrollment session and their timing: the resting face first, then talking
//! and looking around (both `neutral`, since that is what a resting user does), then each
//! gesture in turn, round after round, each with a countdown, a hold and a pause to relax.

/// What a prompt asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ask {
    /// A still, neutral face looking at the camera.
    Rest,
    /// Talking, as to someone in the room.
    Talk,
    /// Looking around the room slowly.
    LookAround,
    /// A gesture (a class name).
    Gesture(String),
}

impl Ask {
    /// The class a prompt's frames teach: `neutral` for the resting kinds.
    pub fn class(&self) -> &str {
        match self {
            Ask::Gesture(g) => g,
            _ => "neutral",
        }
    }

    /// What the user is told, in the imperative.
    pub fn instruction(&self) -> String {
        match self {
            Ask::Rest => "keep a neutral face and look at the camera".into(),
            Ask::Talk => "talk, as you would to someone in the room".into(),
            Ask::LookAround => "look around the room slowly".into(),
            Ask::Gesture(g) => format!("{} now", g.replace('_', " ")),
        }
    }
}

/// One prompt of the session.
#[derive(Debug, Clone, PartialEq)]
pub struct Prompt {
    /// What it asks for.
    pub ask: Ask,
    /// Which repetition of its gesture it is (0-based; 0 for the resting kinds).
    pub rep: usize,
}

/// How long each part of a prompt lasts, seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pace {
    /// The resting face.
    pub rest_s: f64,
    /// Talking.
    pub talk_s: f64,
    /// Looking around.
    pub look_s: f64,
    /// The countdown before a gesture ("smile in 1…"): a neutral face.
    pub ready_s: f64,
    /// "Smile now": the gesture is made and held.
    pub hold_s: f64,
    /// "Relax": back to neutral before the next prompt.
    pub relax_s: f64,
    /// Of the relax time, how long after the hold still counts as the gesture (a person lets
    /// go of it, or was slow to start).
    pub release_s: f64,
}

impl Default for Pace {
    fn default() -> Self {
        Self { rest_s: 5.0, talk_s: 4.0, look_s: 4.0, ready_s: 1.0, hold_s: 1.5, relax_s: 1.0, release_s: 0.5 }
    }
}

impl Pace {
    /// Seconds a prompt takes.
    pub fn seconds(&self, ask: &Ask) -> f64 {
        match ask {
            Ask::Rest => self.rest_s,
            Ask::Talk => self.talk_s,
            Ask::LookAround => self.look_s,
            Ask::Gesture(_) => self.ready_s + self.hold_s + self.relax_s,
        }
    }
}

/// The prompts of a session, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The prompts.
    pub prompts: Vec<Prompt>,
    /// Their timing.
    pub pace: Pace,
}

impl Plan {
    /// Rest, talk, look around, then `reps` rounds of `gestures` (each round in the given order,
    /// so that one round can be held out for validation).
    pub fn new(gestures: &[String], reps: usize, pace: Pace) -> Self {
        let mut prompts: Vec<Prompt> =
            [Ask::Rest, Ask::Talk, Ask::LookAround].into_iter().map(|ask| Prompt { ask, rep: 0 }).collect();
        for rep in 0..reps {
            prompts.extend(gestures.iter().map(|g| Prompt { ask: Ask::Gesture(g.clone()), rep }));
        }
        Self { prompts, pace }
    }

    /// Only gestures: `reps` rounds of `gestures` (the "try it" round, a redo of the missed ones).
    pub fn gestures_only(gestures: &[String], reps: usize, pace: Pace) -> Self {
        let prompts = (0..reps)
            .flat_map(|rep| gestures.iter().map(move |g| Prompt { ask: Ask::Gesture(g.clone()), rep }))
            .collect();
        Self { prompts, pace }
    }

    /// Seconds the whole plan takes when no prompt is repeated.
    pub fn seconds(&self) -> f64 {
        self.prompts.iter().map(|p| self.pace.seconds(&p.ask)).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_gestures_three_times_fit_in_three_minutes() {
        let g: Vec<String> = facepilot_gestures::CLASSES[1..].iter().map(|s| s.to_string()).collect();
        let plan = Plan::new(&g, 3, Pace::default());
        assert_eq!(plan.prompts.len(), 3 + 30);
        assert!(plan.seconds() <= 180.0, "{} s", plan.seconds());
        assert_eq!(plan.prompts[3].ask, Ask::Gesture("smile".into()));
        assert_eq!(plan.prompts[3 + 10].rep, 1, "rounds, not one gesture three times running");
        assert_eq!(plan.prompts[0].ask.class(), "neutral");
        assert_eq!(Ask::Gesture("lip_bite".into()).instruction(), "lip bite now");
    }
}
