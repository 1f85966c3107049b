//! The windows, looked at: `facepilot demo` and `facepilot control --gui` under Xvfb with Mesa's
//! software Vulkan, each saving a screenshot that must show the arena and the panels (many
//! distinct colours where they should be), not a blank or a single-colour frame.
//!
//! Needs `xvfb-run` and Mesa's lavapipe (`scripts/setup.sh --view`, which CI runs); without
//! them it says so and passes, since a machine without them cannot open a window at all.

#![cfg(feature = "view")]

use std::collections::HashSet;
use std::path::Path;
use std::process::Command;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_facepilot")
}

fn can_render() -> bool {
    let xvfb = Command::new("sh").args(["-c", "command -v xvfb-run"]).output().is_ok_and(|o| o.status.success());
    let lavapipe = std::fs::read_dir("/usr/share/vulkan/icd.d")
        .map(|d| d.flatten().any(|e| e.file_name().to_string_lossy().starts_with("lvp_icd")))
        .unwrap_or(false);
    if !(xvfb && lavapipe) {
        eprintln!("skipped: needs xvfb-run and Mesa's software Vulkan (scripts/setup.sh --view)");
    }
    xvfb && lavapipe
}

/// Runs facepilot with `args` under a fresh Xvfb.
fn under_xvfb(args: &[&str]) -> std::process::Output {
    let mut c = Command::new("xvfb-run");
    c.args(["-a", "-s", "-screen 0 1600x900x24", bin()]).args(args);
    // Read when the test runs: a build cache shared by two clones may hold a binary built in the other.
    c.current_dir(
        Path::new(&std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or(env!("CARGO_MANIFEST_DIR").into())).join("../.."),
    );
    c.output().expect("running xvfb-run")
}

/// Distinct colours (quantised to 5 bits a channel) in a region of the picture.
fn colours(img: &image::RgbImage, x0: u32, x1: u32, y0: u32, y1: u32) -> usize {
    let mut seen = HashSet::new();
    for y in y0..y1.min(img.height()) {
        for x in x0..x1.min(img.width()) {
            let p = img.get_pixel(x, y).0;
            seen.insert((p[0] >> 3, p[1] >> 3, p[2] >> 3));
        }
    }
    seen.len()
}

fn load(path: &Path, out: &std::process::Output) -> image::RgbImage {
    assert!(
        out.status.success() && path.exists(),
        "no screenshot ({}): {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    image::open(path).expect("decoding the screenshot").to_rgb8()
}

#[test]
fn demo_window_shows_the_arena_and_the_recognizer() {
    if !can_render() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("demo.png");
    let out = under_xvfb(&[
        "demo",
        "--no-log",
        "--duration",
        "40",
        "--screenshot",
        png.to_str().unwrap(),
        "--screenshot-after",
        "6",
    ]);
    let img = load(&png, &out);
    assert!(img.width() >= 1000 && img.height() >= 600, "size {}×{}", img.width(), img.height());
    // The 3D arena on the left (below the HUD: floor, walls, gates, the robot), the panel on the
    // right (the rendered face, bars, log). Measured: about 290 and 1,600 colours; a blank view
    // or text alone gives a few dozen.
    let split = img.width() - 470;
    let arena = colours(&img, 0, split, 260, img.height());
    let panel = colours(&img, split, img.width(), 0, img.height());
    assert!(arena >= 80, "the 3D view looks blank: {arena} colours");
    assert!(panel >= 200, "the recognizer panel looks blank: {panel} colours");
    // The follow camera keeps the robot (blue body) in view.
    let blue = (0..img.height())
        .flat_map(|y| (0..split).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let [r, g, b] = img.get_pixel(x, y).0.map(i32::from);
            b > r + 60 && b > g + 30
        })
        .count();
    assert!(blue >= 500, "no robot in the 3D view ({blue} blue pixels)");
    // The demo ended early because the window closed, and still printed its summary.
    assert!(String::from_utf8_lossy(&out.stdout).contains("FPS"), "no summary");
}

#[test]
fn control_gui_shows_frame_bars_and_log() {
    if !can_render() {
        return;
    }
    // A headless simulator for the GUI's link.
    let mut sim = Command::new(bin())
        .args(["sim", "--quiet", "--port", "0", "--duration", "60"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(sim.stdout.take().unwrap()), &mut line).unwrap();
    let ports: serde_json::Value = serde_json::from_str(&line).expect("the sim prints its ports");
    let port = ports["robots"][0]["tcp"].as_u64().expect("a tcp port");
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("gui.png");
    let addr = format!("127.0.0.1:{port}");
    let out = under_xvfb(&[
        "control",
        "--connect",
        &addr,
        "--source",
        "synthetic",
        "--true-face",
        "--duration",
        "40",
        "--gui",
        "--screenshot",
        png.to_str().unwrap(),
        "--screenshot-after",
        "5",
    ]);
    let _ = sim.kill();
    let _ = sim.wait();
    let img = load(&png, &out);
    let (w, h) = (img.width(), img.height());
    // The live frame (a rendered face) on the left, bars and log on the right. Measured: about
    // 1,700 and 120 colours.
    let left = colours(&img, 0, w / 2, 0, h);
    let right = colours(&img, w / 2, w, 0, h);
    assert!(left >= 300, "the live frame looks blank: {left} colours");
    assert!(right >= 30, "the bars and log look blank: {right} colours");
}
