//! What the 3D view reads from a running simulator: the static arena, the latest snapshot and
//! the log of judged commands. Read without waiting, so a slow window never holds up the
//! physics.

use bevy::prelude::Resource;
use facepilot_sim::Arena;
use facepilot_sim::Snapshot;
use facepilot_sim::server::{CommandLog, SimServer};
use tokio::sync::{broadcast, watch};

/// A simulator, as a window sees it.
#[derive(Resource)]
pub struct SimFeed {
    /// The static layout (walls, obstacles, course).
    pub arena: Arena,
    /// The latest world state.
    pub snapshots: watch::Receiver<Snapshot>,
    /// Every command the simulator judged.
    pub log: broadcast::Receiver<CommandLog>,
}

impl SimFeed {
    /// A feed from a running simulator server over `arena`.
    pub fn of(server: &SimServer, arena: Arena) -> Self {
        Self { arena, snapshots: server.snapshots.clone(), log: server.log.subscribe() }
    }

    /// The latest snapshot.
    pub fn latest(&self) -> Snapshot {
        self.snapshots.borrow().clone()
    }

    /// The commands judged since the last call (a lagging reader skips what it missed).
    pub fn drain_log(&mut self) -> Vec<CommandLog> {
        let mut out = Vec::new();
        loop {
            match self.log.try_recv() {
                Ok(e) => out.push(e),
                Err(broadcast::error::TryRecvError::Lagged(_)) => continue,
                Err(_) => return out,
            }
        }
    }
}
