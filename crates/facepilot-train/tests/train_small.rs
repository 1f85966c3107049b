//! A short, real training run on a small generated set: validation accuracy must rise well
//! above chance, `--resume` goes on from where it stopped, and `--init-model` fine-tunes it.
//! (The shipped model's full recipe is in models/README.md.)

use facepilot_data::generate::{GenConfig, generate};
use facepilot_model::GbaConfig;
use facepilot_train::{ClipSet, Init, RunData, TrainOptions, train_run};

#[test]
fn a_short_training_run_rises_well_above_chance_resumes_where_it_stopped_and_fine_tunes() {
    let dir = tempfile::tempdir().unwrap();
    let make = |out: &str, subjects, first, seed| {
        let c = GenConfig {
            out: dir.path().join(out),
            subjects,
            first_subject: first,
            clips_per_class: 3,
            frames: 12,
            size: 48,
            seed,
            beards: None,
            camouflage: 0.0,
            classes: None,
            brow_lift: 0.0,
        };
        generate(&c, |_, _| {}).unwrap();
        c.out
    };
    let train_dir = make("train", 8, 0, 1);
    let val_dir = make("val", 3, 500, 2);
    // Four classes that differ in the large (mouth, whole head) keep this quick.
    let classes: Vec<String> = ["neutral", "smile", "mouth_open", "head_tilt"].iter().map(|s| s.to_string()).collect();
    let set = ClipSet::load(&train_dir, Some(&classes), 48, 7, &|_, _| {}).unwrap();
    let val = ClipSet::load(&val_dir, Some(&classes), 48, 7, &|_, _| {}).unwrap();
    assert_eq!(set.clips.len(), 8 * 4 * 3);
    let config = GbaConfig::new()
        .with_width(0.5)
        .with_num_classes(4)
        .with_image_size(48)
        .with_frames(4)
        .with_frame_stride(2)
        .with_proj_dim(64)
        .with_hidden(32)
        .with_attn_dim(32)
        .with_class_names(classes.clone());
    let opts = TrainOptions {
        epochs: 8,
        patience: 8,
        batch: 8,
        lr: 1.5e-3,
        seed: 3,
        augment: true,
        steps_per_epoch: 0,
        pretrain_epochs: 90,
        idle_windows: 0.0,
        shards: 2,
        neutral_weight: 1.0,
        average_tail: false,
        backdrop: 0.0,
        camera_look: 0.0,
        reshape: 0.0,
        luma_gain: 0.0,
        time_budget: None,
    };
    let train: Vec<usize> = (0..set.clips.len()).collect();
    let val_idx: Vec<usize> = (0..val.clips.len()).collect();
    let run = dir.path().join("run");
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let out = train_run(data, &config, &opts, &run, Init::Fresh, &mut |_| {}).unwrap();
    let accs: Vec<f64> = out.state.history.iter().map(|r| r.val_acc).collect();
    eprintln!("validation accuracy per epoch: {accs:.3?}");
    let best = accs.iter().cloned().fold(0.0, f64::max);
    assert!(best >= 0.5, "validation accuracy {best:.3} (chance 0.25): {:?}", out.state.history);
    // The run folder reloads as a model, with its frame sampling.
    let (cfg, _) = facepilot_model::Gba::load(&run.join("best.safetensors"), &facepilot_model::infer::cpu()).unwrap();
    assert_eq!((cfg.frames, cfg.frame_stride, cfg.class_names.clone()), (4, 2, classes));
    let metrics = facepilot_train::metrics::read_metrics(&run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.len(), out.state.epochs_done);

    // Resuming: a run with nothing left to do is an error naming the option to raise.
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let e = train_run(data, &config, &opts, &run, Init::Resume, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("--epochs 8"), "{e}");
    // Early stopping counts from the run's best epoch: with 3 epochs since it, patience 3 allows
    // none more, patience 4 one.
    let state_path = run.join("state.json");
    let mut state: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state_path).unwrap()).unwrap();
    state["bad_epochs"] = 3.into();
    std::fs::write(&state_path, state.to_string()).unwrap();
    let more = |patience| TrainOptions { epochs: 10, patience, pretrain_epochs: 0, ..opts.clone() };
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let e = train_run(data, &config, &more(3), &run, Init::Resume, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("--patience 3") && e.contains("above 3"), "{e}");
    let mut resumed = None;
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let out = train_run(data, &config, &more(4), &run, Init::Resume, &mut |p| {
        if let facepilot_train::train::Progress::Resumed { epochs_done, bad_epochs, .. } = p {
            resumed = Some((epochs_done, bad_epochs));
        }
    })
    .unwrap();
    assert_eq!(resumed, Some((8, 3)));
    let ran = out.state.epochs_done - 8;
    // Epoch 9 either beats the best (and epoch 10 runs) or is the fourth bad one (and stops).
    assert!((ran == 1 && out.state.best_epoch <= 8) || (ran == 2 && out.state.best_epoch >= 9), "{:?}", out.state);

    // Fine-tuning: a new run from the trained weights starts at their level, and counts its
    // epochs from 1.
    let tuned = dir.path().join("tuned");
    let short = TrainOptions { epochs: 1, pretrain_epochs: 0, lr: 1e-4, ..opts.clone() };
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let out = train_run(data, &config, &short, &tuned, Init::Model(run.join("best.safetensors")), &mut |_| {}).unwrap();
    assert_eq!(out.state.history.len(), 1);
    assert!(out.state.history[0].val_acc >= best - 0.15, "fine-tuned {:?} from a best of {best:.3}", out.state.history);
    // A model that is not the network asked for is an error naming the options to give.
    let other = config.clone().with_hidden(16);
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let e = train_run(data, &other, &short, &tuned, Init::Model(run.join("best.safetensors")), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("--width") && e.contains("best.safetensors"), "{e}");
    // A model whose config.json sets the inference switches and names a partner (as the shipped
    // one does) is still the network asked for.
    let shipped = dir.path().join("shipped");
    std::fs::create_dir_all(&shipped).unwrap();
    std::fs::copy(run.join("best.safetensors"), shipped.join("model.safetensors")).unwrap();
    let switched = config
        .clone()
        .with_flip_average(Some(true))
        .with_zoom_view(Some(1.04))
        .with_neutral_bias(Some(0.5))
        .with_partner(Some("mesh".into()))
        .with_partner_weight(Some(0.45));
    std::fs::write(shipped.join("config.json"), serde_json::to_string(&switched).unwrap()).unwrap();
    let data = RunData { set: &set, train: &train, val_set: &val, val: &val_idx };
    let again = dir.path().join("again");
    train_run(data, &config, &short, &again, Init::Model(shipped.join("model.safetensors")), &mut |_| {}).unwrap();
}
