//! The simulator's HUD over the 3D view: the selected robot's state (armed or stopped, speed
//! level, what it holds, camera yaw), its last command with the link's latency, the course and
//! the lap clock, and the keys.

use bevy::prelude::*;
use bevy_egui::{EguiContexts, EguiPrimaryContextPass, egui};

use crate::cameras::ViewCam;
use crate::gui::{AMBER, DIM, GREEN, MonitorRes, RED, status_text};
use crate::scene::SimLatest;

/// Adds the HUD.
pub fn install(app: &mut App) {
    app.add_systems(EguiPrimaryContextPass, draw);
}

/// Draws the HUD (when there is an arena).
pub fn draw(
    mut contexts: EguiContexts,
    latest: Option<Res<SimLatest>>,
    cam: Option<Res<ViewCam>>,
    monitor: Option<Res<MonitorRes>>,
) -> Result {
    let (Some(latest), Some(cam)) = (latest, cam) else { return Ok(()) };
    let ctx = contexts.ctx_mut()?;
    let snap = &latest.snap;
    let Some(r) = snap.robots.get(cam.selected) else { return Ok(()) };
    let frame = egui::Frame::new()
        .fill(egui::Color32::from_rgba_unmultiplied(12, 14, 18, 232))
        .corner_radius(6.0)
        .inner_margin(10.0);
    egui::Area::new(egui::Id::new("hud")).fixed_pos(egui::pos2(12.0, 12.0)).show(ctx, |ui| {
        frame.show(ui, |ui| {
            ui.set_min_width(250.0);
            ui.horizontal(|ui| {
                ui.label(egui::RichText::new(format!("robot {}", r.robot)).strong().size(18.0));
                ui.label(egui::RichText::new(format!("{} of {}", cam.selected + 1, snap.robots.len())).color(DIM));
            });
            ui.horizontal(|ui| {
                let (text, colour) = match (r.armed, r.stopped) {
                    (false, _) => ("DISARMED", DIM),
                    (true, true) => ("ARMED · STOPPED", AMBER),
                    (true, false) => ("ARMED · MOVING", GREEN),
                };
                ui.label(egui::RichText::new(text).strong().color(colour));
            });
            egui::Grid::new("hud-grid").num_columns(2).spacing([12.0, 2.0]).show(ui, |ui| {
                ui.label(egui::RichText::new("speed level").color(DIM));
                ui.label(format!("{} of 3", r.speed_level));
                ui.end_row();
                ui.label(egui::RichText::new("holding").color(DIM));
                ui.label(r.holding.as_deref().unwrap_or("nothing"));
                ui.end_row();
                ui.label(egui::RichText::new("camera yaw").color(DIM));
                ui.label(format!("{:+.0}°", r.camera_yaw.to_degrees()));
                ui.end_row();
                ui.label(egui::RichText::new("last command").color(DIM));
                ui.label(last_command(&latest, &r.robot, monitor.as_deref()));
                ui.end_row();
                if let Some(c) = &r.course {
                    ui.label(egui::RichText::new("course").color(DIM));
                    let parcel = if c.delivered { "parcel delivered" } else { "parcel to deliver" };
                    ui.label(format!("{}: gates {}/{}, {parcel}", c.name, c.gates_passed, c.gates_total));
                    ui.end_row();
                    ui.label(egui::RichText::new("lap").color(DIM));
                    let clock = snap.lap_clock_s.get(cam.selected).copied().flatten();
                    let text = match (clock, c.finished) {
                        (Some(s), true) => egui::RichText::new(format!("{s:.1} s  FINISHED")).strong().color(GREEN),
                        (Some(s), false) => egui::RichText::new(format!("{s:.1} s")).strong(),
                        (None, _) => egui::RichText::new("starts at the first drive command").color(DIM),
                    };
                    ui.label(text);
                    ui.end_row();
                }
                ui.label(egui::RichText::new("sim time").color(DIM));
                ui.label(format!("{:.1} s", snap.time_s));
                ui.end_row();
            });
            ui.add_space(4.0);
            ui.label(
                egui::RichText::new(format!(
                    "[Tab] next robot   [C] camera: {}   arrows, +/- move it",
                    cam.mode.name()
                ))
                .small()
                .color(DIM),
            );
        });
    });
    Ok(())
}

/// The robot's last judged command and its latency: the true round trip when this process
/// sent it (the demo), else the one-way sent → executed time the simulator saw.
fn last_command(latest: &SimLatest, robot: &str, monitor: Option<&MonitorRes>) -> egui::RichText {
    let Some(c) = latest.commands.iter().rev().find(|c| c.robot == robot) else {
        return egui::RichText::new("none yet").color(DIM);
    };
    let latency = match monitor.and_then(|m| m.0.lock().log.back().cloned()) {
        Some(e) if e.command == c.command.to_string() => status_text(&e.status),
        _ => format!("sent->executed {:.2} ms", c.t_us.saturating_sub(c.sent_at_us) as f64 / 1e3),
    };
    match &c.refused {
        None => egui::RichText::new(format!("{}  {latency}", c.command)).strong(),
        Some(why) => egui::RichText::new(format!("{} refused: {why}", c.command)).color(RED),
    }
}
