use std::sync::Arc;
use tracksight::estimate::tracking::*;
fn main() {
    let qa: f64 = std::env::var("QA")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(1e-4);
    let kd: f64 = std::env::var("KD")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.1);
    let wmax: f64 = std::env::var("WMAX")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.6);
    let hz: f64 = std::env::var("HZ")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(10.0);
    for name in ["pad-asphalt", "pad-vinyl", "pad-turf", "pad-grass-gravel"] {
        let t = Arc::new(
            tracksight::terrain::Terrain::builtin(name)
                .unwrap()
                .unwrap(),
        );
        let r = Arc::new(tracksight::robot::RobotDescription::storm());
        let mut line = format!("{name:18}");
        for side in [2.0, 3.0, 4.0, 5.0] {
            let mut m = [0.0; 2];
            for seed in 1..=3 {
                for (i, c) in [Controller::Pd, Controller::Adrc].into_iter().enumerate() {
                    let mut p = TrackingParams {
                        side_m: side,
                        seed,
                        control_hz: hz,
                        ..Default::default()
                    };
                    p.ekf.q_aug = qa;
                    p.controller.kd = kd;
                    p.controller.w_max_radps = wmax;
                    let run = run(
                        t.clone(),
                        r.clone(),
                        tracksight::geom::PlanarPose {
                            x: 1.0,
                            y: 1.0,
                            yaw: 0.0,
                        },
                        c,
                        &p,
                    )
                    .unwrap();
                    assert!(run.completed);
                    m[i] += run.mcte / 3.0;
                }
            }
            line += &format!("  {side}: {:.0}%", 100.0 * (1.0 - m[1] / m[0]));
        }
        println!("{line}");
    }
}
