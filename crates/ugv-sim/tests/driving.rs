//! The driver model in the real worlds: it completes laps both ways without touching a wall,
//! its commands are roughly balanced between left, straight and right, and the campus routes
//! differ in how much off-road they cross.

use ugv_sim::route::{Driver, STEP};
use ugv_sim::world::{World, WorldKind};

fn clearance(w: &World, x: f64, y: f64) -> f64 {
    let mut hits = Vec::new();
    let mut best = f64::INFINITY;
    for k in 0..16 {
        let a = k as f64 * std::f64::consts::TAU / 16.0;
        w.scene
            .cast([x, y], [a.cos(), a.sin()], 5.0, &[], 1, |_| true, &mut hits);
        if let Some(h) = hits.first() {
            best = best.min(h.t);
        }
    }
    best
}

#[test]
fn corridor_laps_both_ways_balanced_and_clear_of_walls() {
    let w = World::build(WorldKind::Corridor, "loop", 3).unwrap();
    let mut d = Driver::new(w.route.clone(), w.driver.clone(), 3);
    let (mut left, mut straight, mut right) = (0u32, 0u32, 0u32);
    let mut min_clear = f64::INFINITY;
    let mut step = 0u64;
    while d.laps < 2 && d.state().t < 900.0 {
        d.step(&w);
        step += 1;
        let s = d.state();
        if step % 10 == 0 {
            if s.cmd_w > 0.1 {
                left += 1;
            } else if s.cmd_w < -0.1 {
                right += 1;
            } else {
                straight += 1;
            }
        }
        if step % 40 == 0 {
            min_clear = min_clear.min(clearance(&w, s.x, s.y));
        }
    }
    assert_eq!(
        d.laps,
        2,
        "two laps (one each way) within 900 s, got {} at t={:.0}",
        d.laps,
        d.state().t
    );
    let n = (left + straight + right) as f64;
    let (l, s, r) = (left as f64 / n, straight as f64 / n, right as f64 / n);
    eprintln!("steering over two laps: left {l:.2} straight {s:.2} right {r:.2}; min wall clearance {min_clear:.2} m");
    assert!(
        l > 0.15 && r > 0.15 && s > 0.15,
        "left {l:.2} straight {s:.2} right {r:.2}"
    );
    // The robot is ~0.5 m wide: its centre stays more than 0.3 m from any wall or can.
    assert!(
        min_clear > 0.3,
        "came within {min_clear:.2} m of an obstacle"
    );
    assert!(d.state().t / STEP > 1.0);
}

#[test]
fn campus_unseen_route_is_half_off_road_when_driven() {
    let w = World::build(WorldKind::Campus, "unseen", 1).unwrap();
    let mut d = Driver::new(w.route.clone(), w.driver.clone(), 1);
    let (mut off, mut all) = (0u32, 0u32);
    let mut max_tilt: f64 = 0.0;
    while d.laps < 1 && d.state().t < 600.0 {
        d.step(&w);
        let s = d.state();
        all += 1;
        if w.off_road([s.x, s.y]) {
            off += 1;
            max_tilt = max_tilt.max(s.roll.abs()).max(s.pitch.abs());
        }
    }
    assert_eq!(d.laps, 1);
    let share = off as f64 / all as f64;
    // Slower off-road, so time there exceeds the 44 % of distance.
    assert!(share > 0.4 && share < 0.7, "{share}");
    assert!(
        max_tilt > 0.02,
        "off-road ground should tilt the vehicle: {max_tilt}"
    );
}
