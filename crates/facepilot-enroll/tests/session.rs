//! A recorded session: the synthetic actor follows the prompts, a prompt whose face was lost is
//! asked again, and the labels and clips come out where the gestures were.

use facepilot_data::actor::Script;
use facepilot_enroll::plan::{Pace, Plan};
use facepilot_enroll::session::{Cue, record};
use facepilot_vision::labels::{Label, Labels};
use facepilot_vision::source::SyntheticSource;
use facepilot_vision::{Frame, FrameSource, SourceError};

fn short_pace() -> Pace {
    Pace { rest_s: 1.5, talk_s: 1.0, look_s: 1.0, ..Pace::default() }
}

fn actor(subject: u64) -> SyntheticSource {
    SyntheticSource::new(subject, 3, &Script::default(), 120.0, 160, facepilot_vision::Pace::Fast)
}

/// The actor's frames, black while `dark` holds for the frame number.
struct Blackout<F: Fn(u64) -> bool + Send> {
    inner: SyntheticSource,
    dark: F,
}

impl<F: Fn(u64) -> bool + Send> FrameSource for Blackout<F> {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let mut f = self.inner.next_frame()?;
        if let Some(f) = f.as_mut().filter(|f| (self.dark)(f.index)) {
            f.rgb.fill(0);
        }
        Ok(f)
    }
    fn fps(&self) -> f32 {
        30.0
    }
    fn describe(&self) -> String {
        "blacked-out actor".into()
    }
    fn actor_mut(&mut self) -> Option<&mut facepilot_data::actor::Actor> {
        self.inner.actor_mut()
    }
}

#[test]
fn the_actor_follows_the_prompts_and_the_labels_say_where() {
    let plan = Plan::new(&["smile".into(), "mouth_open".into()], 2, short_pace());
    let mut source = actor(90_100);
    let mut prompts = 0;
    let rec =
        record(&mut source, &plan, 80, None, &mut |c| prompts += usize::from(matches!(c, Cue::Prompt { .. }))).unwrap();
    assert_eq!(prompts, 7);
    assert_eq!(rec.repeated, 0);
    assert_eq!(rec.crops.len(), ((3.5 + 4.0 * 3.5) * 30.0) as usize);
    assert!(rec.faces() as f64 >= 0.98 * rec.crops.len() as f64, "{} of {} frames", rec.faces(), rec.crops.len());
    // Every gesture the actor performed lies in a span labelled with it.
    let perf = &source.actor().performances;
    assert_eq!(perf.len(), 4);
    for p in perf {
        let apex_s = f64::from(p.timing.apex()) / 30.0;
        let span = rec.labels.at(apex_s).expect("the apex is labelled");
        assert_eq!(span.label, Label::Class(facepilot_gestures::CLASSES[p.class].into()), "apex at {apex_s:.2} s");
    }
    // The labels file reads back as it was written.
    let names: Vec<String> = facepilot_gestures::CLASSES.iter().map(|s| s.to_string()).collect();
    assert_eq!(Labels::parse(&rec.labels.to_text(), &names, "labels").unwrap(), rec.labels);
}

#[test]
fn a_prompt_whose_face_was_lost_is_asked_again() {
    let plan = Plan::new(&["smile".into()], 1, short_pace());
    // Dark through the first smile prompt's hold (from 3.5 s + 1 s of countdown).
    let mut source = Blackout { inner: actor(90_101), dark: |i| (135..165).contains(&i) };
    let mut again = 0;
    let rec = record(&mut source, &plan, 80, None, &mut |c| again += usize::from(c == Cue::Again)).unwrap();
    assert_eq!((again, rec.repeated), (1, 1));
    assert!(rec.given_up.is_empty());
    let smiles: Vec<_> = rec.labels.spans.iter().filter(|s| s.label == Label::Class("smile".into())).collect();
    assert_eq!(smiles.len(), 1, "one smile span, from the second try");
    assert!(smiles[0].start_s >= 7.0 - 1e-9, "{:?}", smiles[0]);
    // Both tries' frames are in the recording; only the second is labelled.
    assert_eq!(rec.crops.len(), ((3.5 + 2.0 * 3.5) * 30.0) as usize);

    // A face that never comes back: given up after three tries, not asked for ever.
    let mut source = Blackout { inner: actor(90_102), dark: |i| i >= 105 };
    let rec = record(&mut source, &plan, 80, None, &mut |_| {}).unwrap();
    assert_eq!(rec.repeated, 2);
    assert_eq!(rec.given_up, vec!["smile (round 1)".to_string()]);
}

#[test]
fn a_source_that_ends_early_is_an_error_naming_it() {
    let plan = Plan::new(&["smile".into()], 3, short_pace());
    let mut source = SyntheticSource::new(90_103, 3, &Script::default(), 4.0, 160, facepilot_vision::Pace::Fast);
    let e = record(&mut source, &plan, 80, None, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("the source ended 4.0 s into the session"), "{e}");
}
