//! Probes the detector on synthetic actor frames: found rate, box vs truth.
use facepilot_data::actor::{Actor, Script};
use facepilot_vision::face::{FaceBox, FaceDetector};

fn main() {
    let th: f64 = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(2.0);
    let mut d = FaceDetector::with_threshold(th).unwrap();
    d.max_side = 4000;
    let img = image::open("crates/facepilot-vision/tests/data/seetaface_test.png").unwrap().to_rgb8();
    let t0 = std::time::Instant::now();
    let faces = d.detect(img.as_raw(), img.width() as usize, img.height() as usize);
    println!("photo {}x{}: {} faces in {:?}", img.width(), img.height(), faces.len(), t0.elapsed());
    d.max_side = 320;
    let size: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(160);
    let (mut found, mut n, mut ratio, mut dx, mut dy, mut ms) = (0, 0, 0.0, 0.0, 0.0, 0.0);
    for subject in 0..20u64 {
        let a = Actor::new(90_000 + subject, 1, &Script::random(20.0, subject));
        for t in (0..300).step_by(15) {
            let (rgb, truth) = a.frame(t, size);
            let t0 = std::time::Instant::now();
            let f = d.detect(&rgb, size, size);
            ms += t0.elapsed().as_secs_f64() * 1e3;
            n += 1;
            if let Some(b) = f.first() {
                found += 1;
                ratio += truth.face.2 / b.w;
                let (cx, cy) = b.centre();
                dx += (truth.face.0 - cx) / b.w;
                dy += (truth.face.1 - cy) / b.w;
            }
        }
    }
    let k = found as f32;
    println!("size {size}: found {found}/{n}; crop/box side {:.3}, centre offset ({:.3}, {:.3}) box sides; {:.2} ms per detection", ratio / k, dx / k, dy / k, ms / n as f64);
    let _ = FaceBox::square(0.0, 0.0, 1.0);
}
