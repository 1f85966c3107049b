//! Personal enrollment (issue #22): a guided session of the user's own gestures makes a model of
//! their face, trained on their own machine in minutes.
//!
//! Layout, in the order of an enrollment: [`plan`] (the prompts and their timing), [`session`]
//! (recording them from a frame source, the face cropped as the live loop crops it, a prompt
//! whose face was lost asked again), [`cut`] (clips around each gesture's apex, neutral clips,
//! held-out repetitions), [`replay`] (synthetic clips of every class, so none is forgotten),
//! [`finetune`] (the shipped network fine-tuned on them, written as a model folder with its
//! report and a calibrated profile), [`tryout`] (the "try it" round: each gesture once more,
//! through the personal model).

pub mod cut;
pub mod finetune;
pub mod plan;
pub mod replay;
pub mod session;
pub mod tryout;

pub use finetune::{EnrollError, EnrollOptions, EnrollReport, enroll_model};
pub use plan::{Ask, Pace, Plan, Prompt};
pub use session::{Cue, Recorded, Session, record};
pub use tryout::{TryResult, try_round};
