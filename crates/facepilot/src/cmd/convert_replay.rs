//! `facepilot convert-replay OLD NEW.mcap`: a recording in the old format (`facepilot-recording
//! 1`, before recordings were MCAP) as an MCAP session recording that `replay:` and Foxglove
//! read: its frames, their times and the synthetic actor's ground truth.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use facepilot_gestures::CLASSES;

/// Arguments of `facepilot convert-replay`.
#[derive(Args, Debug)]
pub struct ConvertReplayArgs {
    /// The old recording.
    old: PathBuf,
    /// The MCAP file to write.
    new: PathBuf,
    /// Replace NEW if it exists.
    #[arg(long)]
    force: bool,
}

/// Runs `facepilot convert-replay`.
pub fn run(a: ConvertReplayArgs) -> Result<()> {
    if a.new.exists() && !a.force {
        bail!("{} exists (--force replaces it)", a.new.display());
    }
    let classes: Vec<String> = CLASSES.iter().map(|c| c.to_string()).collect();
    let stats = facepilot_vision::replay::convert(&a.old, &a.new, &classes)
        .with_context(|| format!("converting {} to {}", a.old.display(), a.new.display()))?;
    println!("{}: {} frames, {} messages", a.new.display(), stats.frames, stats.messages);
    Ok(())
}
