//! A timed screenshot of the window, saved as PNG, after which the window closes: how the
//! README's pictures are made and how tests look at the windows.

use std::path::PathBuf;

use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};

/// Frames drawn before a screenshot may be taken (software rendering compiles shaders first).
const MIN_FRAMES: u32 = 20;

#[derive(Resource)]
struct Plan {
    path: PathBuf,
    after_s: f32,
    frames: u32,
    requested: bool,
}

/// Takes a screenshot to `path` once `after_s` seconds have passed, then closes the window.
pub fn install(app: &mut App, path: PathBuf, after_s: f64) {
    app.insert_resource(Plan { path, after_s: after_s as f32, frames: 0, requested: false }).add_systems(Last, request);
}

fn request(mut commands: Commands, time: Res<Time<Real>>, mut plan: ResMut<Plan>) {
    plan.frames += 1;
    if plan.requested || plan.frames < MIN_FRAMES || time.elapsed_secs() < plan.after_s {
        return;
    }
    plan.requested = true;
    let path = plan.path.clone();
    commands.spawn(Screenshot::primary_window()).observe(
        move |shot: On<ScreenshotCaptured>, mut exit: MessageWriter<AppExit>| {
            let saved = shot
                .image
                .clone()
                .try_into_dynamic()
                .map_err(|e| e.to_string())
                .and_then(|img| img.to_rgb8().save(&path).map_err(|e| e.to_string()));
            match saved {
                Ok(()) => {
                    eprintln!("screenshot saved to {}", path.display());
                    exit.write(AppExit::Success);
                }
                Err(e) => {
                    eprintln!("error: could not save the screenshot to {}: {e}", path.display());
                    exit.write(AppExit::error());
                }
            }
        },
    );
}
