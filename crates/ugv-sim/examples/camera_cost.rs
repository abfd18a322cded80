//! Cost of one camera frame, render vs JPEG, for docs/performance.md:
//! `cargo run --release -p ugv-sim --example camera_cost`.

use std::time::Instant;

use ugv_sim::sensors::camera::{encode_jpeg, render, CameraModel, CameraPose};
use ugv_sim::world::{World, WorldKind};

fn main() {
    for (kind, route) in [(WorldKind::Corridor, "loop"), (WorldKind::Campus, "unseen")] {
        let world = World::build(kind, route, 1).unwrap();
        for sub in [1u32, 2] {
            let model = CameraModel {
                subsample: sub,
                ..CameraModel::default()
            };
            let mut rgb = Vec::new();
            let mut jpeg = Vec::new();
            let n = 60;
            let (mut t_render, mut t_jpeg, mut bytes) = (0.0, 0.0, 0usize);
            for k in 0..n {
                let s = world.route.length * k as f64 / n as f64;
                let (p, t) = world.route.at(s);
                let pose = CameraPose {
                    x: p[0],
                    y: p[1],
                    z: world.rig.camera_z,
                    yaw: t[1].atan2(t[0]),
                    t: k as f64,
                    frame: k,
                };
                let t0 = Instant::now();
                render(&world, &model, &pose, &[], 1, &mut rgb);
                let t1 = Instant::now();
                jpeg.clear();
                encode_jpeg(&rgb, model.width, model.height, model.quality, &mut jpeg).unwrap();
                let t2 = Instant::now();
                t_render += (t1 - t0).as_secs_f64();
                t_jpeg += (t2 - t1).as_secs_f64();
                bytes += jpeg.len();
            }
            println!(
                "{:8} subsample {sub}: render {:.2} ms, JPEG {:.2} ms, {:.0} KB per frame",
                kind.name(),
                t_render * 1e3 / n as f64,
                t_jpeg * 1e3 / n as f64,
                bytes as f64 / n as f64 / 1024.0
            );
        }
    }
}
