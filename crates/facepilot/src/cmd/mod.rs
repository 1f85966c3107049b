//! One module per subcommand, plus the flags they share.

pub mod bench;
pub mod info;
pub mod predict;

use clap::Args;

/// Flags every subcommand takes the same way.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Print one JSON object instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    /// No progress output.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Compute threads for the CPU backend.
    #[arg(long, global = true, default_value_t = 2)]
    pub threads: usize,
}

impl Common {
    /// Applies the thread count (once, before any tensor work).
    pub fn apply(&self) {
        facepilot_model::infer::set_threads(self.threads);
    }
}
