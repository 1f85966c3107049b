//! facepilot's windows (DESIGN §1, §6, §7), on one toolkit: Bevy for the 3D arena, egui panels
//! inside it for the HUD and the recognizer's GUI.
//!
//! Layout: [`feed`] (what a window reads: the simulator's snapshots and command log, the
//! recognizer's [`Monitor`]), [`scene`] (the arena in 3D, following the snapshots), [`cameras`]
//! (follow / orbit / top views and their keys), [`hud`] (the simulator's overlay), [`gui`] (the
//! recognizer's panel), [`capture`] (timed screenshots, for docs and tests).
//!
//! The window only reads: the simulation and the recognizer run elsewhere (their own threads
//! and tasks), exactly as they do headless. [`run`] must be called on the main thread.

pub mod cameras;
pub mod capture;
pub mod feed;
pub mod gui;
pub mod hud;
pub mod scene;

use std::path::PathBuf;
use std::time::Duration;

use bevy::camera::visibility::RenderLayers;
use bevy::camera::{CameraOutputMode, Viewport};
use bevy::prelude::*;
use bevy::render::render_resource::BlendState;
use bevy::window::{PrimaryWindow, WindowResolution};
use bevy::winit::{UpdateMode, WinitSettings};
use bevy_egui::{EguiGlobalSettings, EguiPlugin, EguiPrimaryContextPass, PrimaryEguiContext};

pub use facepilot_vision::Monitor;
pub use feed::SimFeed;

/// What to open.
pub struct ViewOptions {
    /// Window title.
    pub title: String,
    /// The simulator to show in 3D (`sim --view`, `demo`).
    pub sim: Option<SimFeed>,
    /// The recognizer to show (`control --gui`, `demo`).
    pub monitor: Option<Monitor>,
    /// Window size in logical pixels.
    pub size: (u32, u32),
    /// Highest redraw rate; the window redraws no faster, so it leaves the CPU to the recognizer.
    pub max_fps: f64,
    /// Save a screenshot here after `screenshot_after_s` seconds, then close.
    pub screenshot: Option<PathBuf>,
    /// When to take it.
    pub screenshot_after_s: f64,
    /// Close the window after this many seconds.
    pub close_after_s: Option<f64>,
}

impl Default for ViewOptions {
    fn default() -> Self {
        Self {
            title: "facepilot".into(),
            sim: None,
            monitor: None,
            size: (1280, 720),
            max_fps: 30.0,
            screenshot: None,
            screenshot_after_s: 5.0,
            close_after_s: None,
        }
    }
}

/// Why no window opened.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// No X display to open a window on.
    #[error("no display: DISPLAY is not set (run headless, or under xvfb-run)")]
    NoDisplay,
    /// Nothing to show.
    #[error("nothing to show: give the view a simulator, a recognizer or both")]
    Empty,
    /// Bevy stopped with an error (no GPU adapter, a lost surface, …).
    #[error("the window failed: {0} (software rendering needs Mesa's Vulkan driver: scripts/setup.sh --view)")]
    Failed(String),
}

/// Whether a window can open here (an X display; this build has no Wayland back end).
pub fn display_available() -> bool {
    std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty())
}

/// The width of the recognizer panel when it sits beside the 3D view, logical pixels.
pub const SIDE_PANEL_WIDTH: f32 = 470.0;

/// Which windows share the screen.
#[derive(Resource, Clone, Copy, PartialEq, Eq, Debug)]
pub enum Layout {
    /// The 3D arena with its HUD.
    Sim,
    /// The recognizer's GUI alone.
    Gui,
    /// The 3D arena on the left, the recognizer's GUI on the right.
    Both,
}

/// Opens the window and runs it until it is closed (or its screenshot is saved).
pub fn run(opts: ViewOptions) -> Result<(), ViewError> {
    if !display_available() {
        return Err(ViewError::NoDisplay);
    }
    let layout = match (&opts.sim, &opts.monitor) {
        (Some(_), Some(_)) => Layout::Both,
        (Some(_), None) => Layout::Sim,
        (None, Some(_)) => Layout::Gui,
        (None, None) => return Err(ViewError::Empty),
    };
    let frame_time = Duration::from_secs_f64(1.0 / opts.max_fps.max(1.0));
    // The window's own frame rate, reported when it closes.
    let frames = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counter = frames.clone();
    let opened = std::time::Instant::now();
    // Bevy panics when it finds no GPU adapter (while building its plugins) or loses the
    // surface: both become an error the caller can act on (go on headless).
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
        let mut app = App::new();
        app.add_plugins(
            DefaultPlugins
                .set(WindowPlugin {
                    primary_window: Some(Window {
                        title: opts.title.clone(),
                        resolution: WindowResolution::new(opts.size.0, opts.size.1),
                        ..default()
                    }),
                    ..default()
                })
                .set(bevy::log::LogPlugin { filter: "warn,wgpu=error,naga=error".into(), ..default() }),
        )
        .add_plugins(EguiPlugin::default())
        .insert_resource(WinitSettings {
            focused_mode: UpdateMode::reactive(frame_time),
            unfocused_mode: UpdateMode::reactive(frame_time),
        })
        .insert_resource(ClearColor(Color::srgb(0.09, 0.10, 0.12)))
        .insert_resource(layout)
        .add_systems(Startup, spawn_cameras)
        .add_systems(
            EguiPrimaryContextPass,
            (style.before(gui::draw).before(hud::draw), fit_viewport.after(gui::draw).after(hud::draw)),
        );
        if let Some(sim) = opts.sim {
            scene::install(&mut app, sim);
            cameras::install(&mut app);
            hud::install(&mut app);
        }
        if let Some(monitor) = opts.monitor.clone() {
            gui::install(&mut app, monitor);
        }
        if let Some(path) = opts.screenshot {
            capture::install(&mut app, path, opts.screenshot_after_s);
        }
        if let Some(s) = opts.close_after_s {
            app.insert_resource(CloseAfter(s as f32)).add_systems(Last, close_after);
        }
        app.add_systems(Last, move || {
            counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        });
        app.run()
    }));
    let (n, s) = (frames.load(std::sync::atomic::Ordering::Relaxed), opened.elapsed().as_secs_f64());
    if n > 0 {
        eprintln!("window: {n} frames in {s:.1} s ({:.1} FPS)", n as f64 / s.max(1e-9));
    }
    match outcome {
        Ok(AppExit::Success) => Ok(()),
        Ok(AppExit::Error(code)) => Err(ViewError::Failed(format!("exit code {code}"))),
        Err(panic) => {
            let why = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic in the renderer".into());
            Err(ViewError::Failed(why))
        }
    }
}

/// Brighter text than egui's default dark theme: the panels are read at a glance.
fn style(mut contexts: bevy_egui::EguiContexts, mut done: Local<bool>) -> Result {
    if !*done {
        let ctx = contexts.ctx_mut()?;
        let mut visuals = bevy_egui::egui::Visuals::dark();
        visuals.widgets.noninteractive.fg_stroke.color = bevy_egui::egui::Color32::from_gray(225);
        ctx.set_visuals(visuals);
        *done = true;
    }
    Ok(())
}

#[derive(Resource)]
struct CloseAfter(f32);

fn close_after(time: Res<Time<Real>>, after: Res<CloseAfter>, mut exit: MessageWriter<AppExit>) {
    if time.elapsed_secs() >= after.0 {
        exit.write(AppExit::Success);
    }
}

/// The 3D camera (when there is an arena) and the egui camera drawn over it.
fn spawn_cameras(mut commands: Commands, layout: Res<Layout>, mut egui: ResMut<EguiGlobalSettings>) {
    egui.auto_create_primary_context = false;
    let over_3d = *layout != Layout::Gui;
    if over_3d {
        cameras::spawn(&mut commands);
    }
    let mut camera = Camera { order: 1, ..default() };
    if over_3d {
        camera.output_mode = CameraOutputMode::Write {
            blend_state: Some(BlendState::ALPHA_BLENDING),
            clear_color: ClearColorConfig::None,
        };
        camera.clear_color = ClearColorConfig::Custom(Color::NONE);
    }
    commands.spawn((PrimaryEguiContext, Camera2d, RenderLayers::none(), Msaa::Off, camera));
}

/// Keeps the 3D camera's viewport to the part of the window the recognizer panel leaves free.
fn fit_viewport(
    layout: Res<Layout>,
    window: Single<&Window, With<PrimaryWindow>>,
    mut cams: Query<&mut Camera, With<Camera3d>>,
) {
    let Ok(mut cam) = cams.single_mut() else { return };
    let (w, h) = (window.physical_width(), window.physical_height());
    let panel = if *layout == Layout::Both { (SIDE_PANEL_WIDTH * window.scale_factor()) as u32 } else { 0 };
    if w <= panel + 16 || h < 16 {
        return;
    }
    let want = Viewport { physical_position: UVec2::ZERO, physical_size: UVec2::new(w - panel, h), ..default() };
    if cam.viewport.as_ref().map(|v| (v.physical_position, v.physical_size))
        != Some((want.physical_position, want.physical_size))
    {
        cam.viewport = Some(want);
    }
}
