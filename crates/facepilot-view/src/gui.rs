//! The recognizer's GUI: the live frame with the face box, the current gesture, a probability
//! bar per class with its threshold, the command log with acks and round trips, the link, FPS
//! and detection delay. Alone it fills the window (`control --gui`); beside the 3D view it is a
//! panel on the right (`demo`).

use bevy::asset::RenderAssetUsages;
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use bevy_egui::{EguiContexts, EguiPrimaryContextPass, EguiTextureHandle, egui};
use facepilot_vision::Monitor;
use facepilot_vision::monitor::{CommandStatus, MonitorState};

use crate::{Layout, SIDE_PANEL_WIDTH};

/// The recognizer being shown.
#[derive(Resource, Clone)]
pub struct MonitorRes(pub Monitor);

/// How long the window stays open once the loop has ended, showing how it ended.
pub const LINGER_S: f32 = 5.0;

/// Adds the GUI.
pub fn install(app: &mut App, monitor: Monitor) {
    app.insert_resource(MonitorRes(monitor))
        .add_systems(EguiPrimaryContextPass, draw)
        .add_systems(Last, close_when_over);
}

/// Closes the window [`LINGER_S`] after the loop ended.
fn close_when_over(
    monitor: Res<MonitorRes>,
    time: Res<Time<Real>>,
    mut ended_at: Local<Option<f32>>,
    mut exit: MessageWriter<AppExit>,
) {
    if ended_at.is_none() && monitor.0.lock().finished.is_some() {
        *ended_at = Some(time.elapsed_secs());
    }
    if ended_at.is_some_and(|t| time.elapsed_secs() - t >= LINGER_S) {
        exit.write(AppExit::Success);
    }
}

// The panels' colours: good or over threshold, bad, waiting, a plain bar, secondary text.
pub(crate) const GREEN: egui::Color32 = egui::Color32::from_rgb(90, 220, 110);
pub(crate) const RED: egui::Color32 = egui::Color32::from_rgb(240, 90, 80);
pub(crate) const AMBER: egui::Color32 = egui::Color32::from_rgb(240, 190, 60);
const BLUE: egui::Color32 = egui::Color32::from_rgb(80, 140, 240);
pub(crate) const DIM: egui::Color32 = egui::Color32::from_rgb(165, 170, 180);

/// A command's outcome in words.
pub fn status_text(s: &CommandStatus) -> String {
    match s {
        CommandStatus::Pending => "waiting for ack".into(),
        CommandStatus::Executed(ms) => format!("ack {ms:.2} ms"),
        CommandStatus::Refused(ms) => format!("refused, {ms:.2} ms"),
        CommandStatus::Dropped => "dropped".into(),
    }
}

/// The live frame as a Bevy image, rewritten in place when a new frame arrives (a new egui
/// texture per frame would never be on the GPU in time to be drawn).
#[derive(Default)]
pub struct FrameTexture {
    image: Option<(Handle<Image>, egui::TextureId, usize, usize)>,
    index: Option<u64>,
}

fn rgba(rgb: &[u8]) -> Vec<u8> {
    rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect()
}

impl FrameTexture {
    fn update(
        &mut self,
        f: &facepilot_vision::monitor::LiveFrame,
        images: &mut Assets<Image>,
        contexts: &mut EguiContexts,
    ) {
        if self.index == Some(f.index) || f.rgb.len() != f.width * f.height * 3 {
            return;
        }
        self.index = Some(f.index);
        if let Some((h, _, w, ht)) = &self.image
            && (*w, *ht) == (f.width, f.height)
            && let Some(mut img) = images.get_mut(h)
        {
            img.data = Some(rgba(&f.rgb));
            return;
        }
        let size = Extent3d { width: f.width as u32, height: f.height as u32, depth_or_array_layers: 1 };
        let img = Image::new(
            size,
            TextureDimension::D2,
            rgba(&f.rgb),
            TextureFormat::Rgba8UnormSrgb,
            RenderAssetUsages::all(),
        );
        let handle = images.add(img);
        let id = contexts.add_image(EguiTextureHandle::Strong(handle.clone()));
        self.image = Some((handle, id, f.width, f.height));
    }
}

/// Draws the GUI.
pub fn draw(
    mut contexts: EguiContexts,
    monitor: Option<Res<MonitorRes>>,
    layout: Res<Layout>,
    mut images: ResMut<Assets<Image>>,
    mut texture: Local<FrameTexture>,
) -> Result {
    let Some(monitor) = monitor else { return Ok(()) };
    // Copy out what is drawn, so the loop's lock is held for a moment only.
    let state = monitor.0.lock().clone();
    if let Some(f) = &state.frame {
        texture.update(f, &mut images, &mut contexts);
    }
    let ctx = contexts.ctx_mut()?.clone();
    let mut root = egui::Ui::new(
        ctx.clone(),
        "recognizer-root".into(),
        egui::UiBuilder::new().layer_id(egui::LayerId::background()).max_rect(ctx.viewport_rect()),
    );
    let tex = texture.image.as_ref().map(|i| i.1);
    if state.prompt.is_some() {
        // An enrollment: the prompt, the progress and the face, no robot.
        egui::CentralPanel::default().show(&mut root, |ui| {
            enrollment_header(ui, &state);
            ui.separator();
            live_view(ui, &state, tex, 480.0);
        });
    } else if *layout == Layout::Gui {
        egui::CentralPanel::default().show(&mut root, |ui| {
            header(ui, &state);
            stop_button(ui, &monitor.0);
            ui.separator();
            ui.columns(2, |cols| {
                live_view(&mut cols[0], &state, tex, 400.0);
                gesture(&mut cols[0], &state);
                bars(&mut cols[1], &state);
                cols[1].separator();
                command_log(&mut cols[1], &state);
            });
        });
    } else {
        egui::Panel::right("recognizer").exact_size(SIDE_PANEL_WIDTH).resizable(false).show(&mut root, |ui| {
            header(ui, &state);
            stop_button(ui, &monitor.0);
            ui.separator();
            ui.horizontal_top(|ui| {
                live_view(ui, &state, tex, 200.0);
                ui.vertical(|ui| gesture(ui, &state));
            });
            bars(ui, &state);
            ui.separator();
            command_log(ui, &state);
        });
    }
    Ok(())
}

fn header(ui: &mut egui::Ui, s: &MonitorState) {
    ui.horizontal(|ui| {
        ui.heading("Recognizer");
        let (text, colour) = if s.link == "connected" { ("LINK UP", GREEN) } else { ("LINK DOWN", RED) };
        ui.label(egui::RichText::new(text).strong().color(colour)).on_hover_text(&s.link);
    });
    ui.label(egui::RichText::new(&s.source).color(DIM).small());
    ui.horizontal(|ui| {
        ui.label(egui::RichText::new(format!("{:.1} FPS", s.fps)).strong());
        ui.label(egui::RichText::new(format!("recognizer {:.1} ms/frame", s.recognizer_ms)).color(DIM));
        let delay = s.detection_delay_ms.map_or("-".to_string(), |d| format!("{d:.1} ms"));
        ui.label(egui::RichText::new(format!("detection delay {delay}")).color(DIM));
    });
    if let Some(done) = &s.finished {
        ui.label(egui::RichText::new(done).color(AMBER));
    }
}

/// An enrollment's prompt, big, its progress and what is wrong (no face).
fn enrollment_header(ui: &mut egui::Ui, s: &MonitorState) {
    ui.horizontal(|ui| {
        ui.heading("Enrollment");
        ui.label(egui::RichText::new(&s.source).color(DIM).small());
    });
    if let Some(prompt) = &s.prompt {
        ui.add_space(6.0);
        ui.label(egui::RichText::new(prompt).size(30.0).strong().color(egui::Color32::WHITE));
    }
    if let Some(p) = s.progress {
        ui.add(egui::ProgressBar::new(p.clamp(0.0, 1.0)).show_percentage());
    }
    let face = if s.face.is_some() {
        egui::RichText::new("face tracked").color(GREEN)
    } else {
        egui::RichText::new("no face: look at the camera (this prompt will be asked again)").color(RED)
    };
    ui.label(face);
    if let Some(done) = &s.finished {
        ui.label(egui::RichText::new(done).color(AMBER));
    }
}

/// The emergency stop: `STOP` on the loop's next frame, whatever the face does.
fn stop_button(ui: &mut egui::Ui, monitor: &facepilot_vision::Monitor) {
    let text = egui::RichText::new("STOP").heading().strong().color(egui::Color32::WHITE);
    let button = egui::Button::new(text).fill(RED).min_size(egui::vec2(120.0, 30.0));
    if ui.add(button).on_hover_text("halt the robot now (space bar in the terminal)").clicked() {
        monitor.stop_button().press();
    }
}

/// The frame with its face box.
fn live_view(ui: &mut egui::Ui, s: &MonitorState, tex: Option<egui::TextureId>, max_side: f32) {
    ui.vertical(|ui| {
        let side = max_side.min(ui.available_width());
        let (rect, _) = ui.allocate_exact_size(egui::vec2(side, side), egui::Sense::hover());
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 4.0, egui::Color32::from_gray(20));
        if let (Some(t), Some(f)) = (tex, &s.frame) {
            // Keep the frame's aspect inside the square.
            let (w, h) = (f.width as f32, f.height as f32);
            let scale = (side / w).min(side / h);
            let img = egui::Rect::from_center_size(rect.center(), egui::vec2(w * scale, h * scale));
            painter.image(
                t,
                img,
                egui::Rect::from_min_max(egui::pos2(0.0, 0.0), egui::pos2(1.0, 1.0)),
                egui::Color32::WHITE,
            );
            if let Some(b) = &s.face {
                let r = egui::Rect::from_min_size(
                    img.min + egui::vec2(b.x * scale, b.y * scale),
                    egui::vec2(b.w * scale, b.h * scale),
                );
                painter.rect_stroke(r, 2.0, egui::Stroke::new(2.0, GREEN), egui::StrokeKind::Outside);
            }
        } else {
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "waiting for frames",
                egui::FontId::proportional(16.0),
                DIM,
            );
        }
        let banner = match (s.face_lost, s.calibrating) {
            (true, _) => Some(("FACE LOST -> STOP", egui::Color32::from_rgba_unmultiplied(160, 20, 20, 220))),
            (false, true) => Some(("CALIBRATING", egui::Color32::from_rgba_unmultiplied(150, 100, 0, 220))),
            _ => None,
        };
        if let Some((text, colour)) = banner.filter(|_| s.frame.is_some()) {
            let band = egui::Rect::from_min_size(rect.min + egui::vec2(0.0, side - 30.0), egui::vec2(side, 30.0));
            painter.rect_filled(band, 0.0, colour);
            painter.text(
                band.center(),
                egui::Align2::CENTER_CENTER,
                text,
                egui::FontId::proportional(18.0),
                egui::Color32::WHITE,
            );
        }
    });
}

/// The current gesture, big, and the face's state.
fn gesture(ui: &mut egui::Ui, s: &MonitorState) {
    ui.label(egui::RichText::new("current gesture").color(DIM).small());
    match s.top() {
        Some((name, p)) => {
            let i = s.classes.iter().position(|c| c == name);
            let over = i.and_then(|i| s.thresholds.get(i)).is_some_and(|t| p >= *t);
            let colour = if name == "neutral" {
                egui::Color32::from_gray(200)
            } else if over {
                GREEN
            } else {
                AMBER
            };
            ui.label(egui::RichText::new(name).size(24.0).strong().color(colour));
            ui.label(egui::RichText::new(format!("{:.0} %", p * 100.0)).size(18.0).color(colour));
        }
        None => {
            ui.label(egui::RichText::new("filling the window...").size(16.0).color(DIM));
        }
    }
    ui.add_space(6.0);
    let face = match (&s.face, s.face_lost) {
        (Some(b), _) => egui::RichText::new(format!("face tracked, {:.0}x{:.0} px", b.w, b.h)).color(GREEN),
        (None, true) if s.frame.is_some() => egui::RichText::new("no face: robot stopped").color(RED),
        _ => egui::RichText::new("looking for a face").color(DIM),
    };
    ui.label(face.small());
    if s.calibrating {
        ui.label(egui::RichText::new("calibrating on the resting face: keep a neutral face").color(AMBER).small());
    }
}

/// One bar per class: its probability, its threshold as a tick, green when over it.
fn bars(ui: &mut egui::Ui, s: &MonitorState) {
    ui.label(egui::RichText::new("class probabilities (tick: threshold)").color(DIM).small());
    let probs = s.probabilities.clone().unwrap_or_else(|| vec![0.0; s.classes.len()]);
    for (i, name) in s.classes.iter().enumerate() {
        let p = probs.get(i).copied().unwrap_or(0.0).clamp(0.0, 1.0);
        let thr = s.thresholds.get(i).copied().unwrap_or(1.0).clamp(0.0, 1.0);
        ui.horizontal(|ui| {
            ui.add_sized([104.0, 16.0], egui::Label::new(egui::RichText::new(name).monospace().small()));
            let w = (ui.available_width() - 44.0).max(40.0);
            let (rect, _) = ui.allocate_exact_size(egui::vec2(w, 13.0), egui::Sense::hover());
            let painter = ui.painter_at(rect);
            painter.rect_filled(rect, 2.0, egui::Color32::from_gray(45));
            let colour = if name == "neutral" {
                egui::Color32::from_gray(130)
            } else if p >= thr {
                GREEN
            } else {
                BLUE
            };
            let fill = egui::Rect::from_min_size(rect.min, egui::vec2(w * p, rect.height()));
            painter.rect_filled(fill, 2.0, colour);
            let x = rect.min.x + w * thr;
            painter.line_segment(
                [egui::pos2(x, rect.min.y - 1.0), egui::pos2(x, rect.max.y + 1.0)],
                egui::Stroke::new(2.0, egui::Color32::WHITE),
            );
            ui.label(egui::RichText::new(format!("{:>3.0}%", p * 100.0)).monospace().small());
        });
    }
}

/// Commands sent, newest at the bottom, with what became of them.
fn command_log(ui: &mut egui::Ui, s: &MonitorState) {
    ui.label(egui::RichText::new(format!("commands ({} sent)", s.log.len())).color(DIM).small());
    egui::ScrollArea::vertical().stick_to_bottom(true).auto_shrink([false, false]).show(ui, |ui| {
        for e in &s.log {
            let who = match &e.gesture {
                Some(g) => format!("{g} {:.2}", e.probability),
                None => "face lost".to_string(),
            };
            let colour = match e.status {
                CommandStatus::Executed(_) => egui::Color32::WHITE,
                CommandStatus::Pending => AMBER,
                CommandStatus::Refused(_) | CommandStatus::Dropped => RED,
            };
            ui.label(
                egui::RichText::new(format!(
                    "{:>6.1} s  {who:<20} -> {:<4} {}",
                    e.t_s,
                    e.command,
                    status_text(&e.status)
                ))
                .monospace()
                .small()
                .color(colour),
            );
        }
    });
}
