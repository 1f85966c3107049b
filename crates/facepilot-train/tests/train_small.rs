//! A short, real training run on a small generated set: validation accuracy must rise well
//! above chance. (The shipped model's full recipe is in models/README.md.)

use facepilot_data::generate::{GenConfig, generate};
use facepilot_model::GbaConfig;
use facepilot_train::{ClipSet, Init, RunData, TrainOptions, train_run};

#[test]
fn a_short_training_run_rises_well_above_chance() {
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
            classes: None,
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
    let metrics = facepilot_train::train::read_metrics(&run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.len(), out.state.epochs_done);
}
