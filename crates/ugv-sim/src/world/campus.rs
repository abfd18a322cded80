//! An outdoor campus: industrial buildings and sheds in the west, a parking lot with rows of
//! cars and lamp posts in the middle, vegetation on uneven ground in the east. Two routes as
//! in the seed study: `training` (mostly pavement, one short spur off-road: about 6 % of the
//! time) and `unseen` (about half off-road).

use super::{Region, Rig, World, WorldKind};
use crate::rng::Rng;
use crate::route::{DriverParams, Route};
use crate::scene::{Cylinder, Material, Scene, Wall};

/// West edge of the parking lot / east edge of the industrial area (m).
pub const PARKING_X: f64 = 0.0;
/// West edge of the off-road area (m).
pub const OFFROAD_X: f64 = 100.0;
const MIN_X: f64 = -170.0;
const MAX_X: f64 = 260.0;
const MIN_Y: f64 = -90.0;
const MAX_Y: f64 = 90.0;

/// The route names this world knows.
pub const ROUTES: [&str; 2] = ["training", "unseen"];

fn route_points(name: &str) -> Option<Vec<[f64; 2]>> {
    match name {
        // Mostly pavement, as the study's training route: a loop through the industrial area
        // and the parking lot with one short spur past the off-road edge (x = 100), so that
        // the classifier sees vegetation and the rigid EKF's slip stays a small share.
        "training" => Some(vec![
            [-120.0, -40.0],
            [106.0, -40.0],
            [106.0, -24.0],
            [60.0, -24.0],
            [60.0, 40.0],
            [-120.0, 40.0],
        ]),
        "unseen" => Some(vec![
            [-40.0, -45.0],
            [200.0, -45.0],
            [200.0, 45.0],
            [-40.0, 45.0],
        ]),
        _ => None,
    }
}

fn rounded(pts: &[[f64; 2]], r: f64) -> Vec<[f64; 2]> {
    // Corners become arcs of radius r, so the driver turns smoothly.
    let n = pts.len();
    let mut out = Vec::new();
    for i in 0..n {
        let p = pts[i];
        let a = pts[(i + n - 1) % n];
        let b = pts[(i + 1) % n];
        let da = norm([a[0] - p[0], a[1] - p[1]]);
        let db = norm([b[0] - p[0], b[1] - p[1]]);
        let s = [p[0] + da[0] * r, p[1] + da[1] * r];
        let e = [p[0] + db[0] * r, p[1] + db[1] * r];
        let c = [p[0] + (da[0] + db[0]) * r, p[1] + (da[1] + db[1]) * r];
        let a0 = (s[1] - c[1]).atan2(s[0] - c[0]);
        let mut a1 = (e[1] - c[1]).atan2(e[0] - c[0]);
        while a1 - a0 > std::f64::consts::PI {
            a1 -= std::f64::consts::TAU;
        }
        while a0 - a1 > std::f64::consts::PI {
            a1 += std::f64::consts::TAU;
        }
        for k in 0..=8 {
            let ang = a0 + (a1 - a0) * k as f64 / 8.0;
            out.push([c[0] + r * ang.cos(), c[1] + r * ang.sin()]);
        }
    }
    out
}

fn norm(v: [f64; 2]) -> [f64; 2] {
    let l = (v[0] * v[0] + v[1] * v[1]).sqrt();
    [v[0] / l, v[1] / l]
}

fn near_routes(p: [f64; 2], clear: f64) -> bool {
    ROUTES.iter().any(|r| {
        let pts = route_points(r).unwrap();
        (0..pts.len()).any(|i| {
            let a = pts[i];
            let b = pts[(i + 1) % pts.len()];
            seg_dist(p, a, b) < clear
        })
    })
}

fn seg_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let e = [b[0] - a[0], b[1] - a[1]];
    let l2 = e[0] * e[0] + e[1] * e[1];
    let f = (((p[0] - a[0]) * e[0] + (p[1] - a[1]) * e[1]) / l2).clamp(0.0, 1.0);
    let q = [a[0] + f * e[0], a[1] + f * e[1]];
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
}

fn boxed(walls: &mut Vec<Wall>, c: [f64; 2], half: [f64; 2], hi: f64, mat: Material) {
    let p = [
        [c[0] - half[0], c[1] - half[1]],
        [c[0] + half[0], c[1] - half[1]],
        [c[0] + half[0], c[1] + half[1]],
        [c[0] - half[0], c[1] + half[1]],
    ];
    for i in 0..4 {
        walls.push(Wall {
            a: p[i],
            b: p[(i + 1) % 4],
            lo: 0.0,
            hi,
            mat,
        });
    }
}

/// Builds the campus world with route `route` (`training` or `unseen`).
pub fn build(route: &str, seed: u64) -> Result<World, String> {
    let pts = route_points(route).ok_or_else(|| {
        format!("unknown campus route `{route}`, expected one of: training, unseen")
    })?;
    // The world's layout is the same for every seed and route (the routes share it, as the
    // seed study's two routes share one campus); only dynamic details vary.
    let mut rng = Rng::new(0x5eed_ca3b, "campus-layout");
    let _ = seed;
    let mut walls = Vec::new();
    let mut cyls = Vec::new();
    let clear = |p: [f64; 2], r: f64| !near_routes(p, r + 4.0);
    // Industrial: buildings in a grid, sheds between.
    let mut x = -160.0;
    while x < PARKING_X - 15.0 {
        for yc in [-70.0, -12.0, 12.0, 70.0] {
            let half = [rng.range(8.0, 14.0), rng.range(6.0, 10.0)];
            let c = [x + half[0], yc + rng.range(-3.0, 3.0)];
            let r = half[0].max(half[1]) * 1.42;
            if clear(c, r) {
                let hi = rng.range(7.0, 16.0);
                boxed(
                    &mut walls,
                    c,
                    half,
                    hi,
                    Material::Building(rng.next_u64() as u8 % 4),
                );
            }
        }
        for yc in [-52.0, 52.0, -28.0, 28.0] {
            let c = [x + rng.range(0.0, 20.0), yc + rng.range(-2.0, 2.0)];
            let half = [rng.range(3.0, 5.0), rng.range(2.5, 4.0)];
            if clear(c, 6.5) {
                boxed(&mut walls, c, half, rng.range(3.0, 4.5), Material::Shed);
            }
        }
        x += 32.0;
    }
    // Parking lot: rows of cars with gaps, lamp posts.
    for row in [-58.0, -26.0, -18.0, 18.0, 26.0, 58.0] {
        let mut x = PARKING_X + 6.0;
        while x < OFFROAD_X - 6.0 {
            if rng.uniform() < 0.7 {
                let c = [x, row];
                if clear(c, 2.5) {
                    boxed(
                        &mut walls,
                        c,
                        [0.9, 2.25],
                        rng.range(1.4, 1.7),
                        Material::Car(rng.next_u64() as u8 % 6),
                    );
                }
            }
            x += 2.8;
        }
    }
    let mut x = PARKING_X + 10.0;
    while x < OFFROAD_X {
        for y in [-33.0, 0.0, 33.0] {
            if clear([x, y], 0.2) {
                cyls.push(Cylinder {
                    c: [x, y],
                    r: 0.12,
                    lo: 0.0,
                    hi: 8.0,
                    mat: Material::Pole,
                });
            }
        }
        x += 25.0;
    }
    // Off-road: trees and bushes, denser away from the tracks.
    for _ in 0..900 {
        let c = [
            rng.range(OFFROAD_X + 2.0, MAX_X - 5.0),
            rng.range(MIN_Y + 5.0, MAX_Y - 5.0),
        ];
        let tree = rng.uniform() < 0.45;
        let r = if tree {
            rng.range(0.25, 0.6)
        } else {
            rng.range(0.4, 1.3)
        };
        if !clear(c, r) {
            continue;
        }
        let (hi, mat) = if tree {
            (rng.range(4.0, 11.0), Material::Tree)
        } else {
            (rng.range(0.5, 1.6), Material::Bush)
        };
        cyls.push(Cylinder {
            c,
            r,
            lo: 0.0,
            hi,
            mat,
        });
    }
    let rect = |x0: f64, x1: f64| vec![[x0, MIN_Y], [x1, MIN_Y], [x1, MAX_Y], [x0, MAX_Y]];
    let regions = vec![
        Region {
            class: "industrial".into(),
            polygon: rect(MIN_X, PARKING_X),
        },
        Region {
            class: "parking_lot".into(),
            polygon: rect(PARKING_X, OFFROAD_X),
        },
        Region {
            class: "off_road".into(),
            polygon: rect(OFFROAD_X, MAX_X),
        },
    ];
    let path = Route::new(rounded(&pts, 8.0));
    Ok(World {
        kind: WorldKind::Campus,
        route_name: route.to_string(),
        scene: Scene::new(walls, cyls, None, 4.0),
        route: path,
        driver: DriverParams {
            v_max: 4.0,
            a_lat: 1.2,
            a_lon: 1.0,
            w_max: 1.0,
            weave: 0.35,
            alternate: false,
        },
        regions,
        walkers: Vec::new(),
        nudges: Vec::new(),
        rig: Rig {
            lidar_z: 1.8,
            lidar_x: 0.3,
            camera_z: 1.4,
            camera_x: 0.9,
        },
        raster: Default::default(),
    }
    .finish())
}

/// Ground height (m): flat pavement, bumps and dips blending in over 10 m into the off-road.
pub fn terrain_height(_w: &World, x: f64, y: f64) -> f64 {
    let f = ((x - OFFROAD_X) / 10.0).clamp(0.0, 1.0);
    if f == 0.0 {
        return 0.0;
    }
    let f = f * f * (3.0 - 2.0 * f);
    f * (0.18 * (x / 6.3).sin() * (y / 4.7).cos() + 0.08 * (x / 2.1 + y / 3.3).sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn off_road_share(w: &World) -> f64 {
        let n = 2000;
        let k = (0..n)
            .filter(|i| {
                let (p, _) = w.route.at(w.route.length * *i as f64 / n as f64);
                w.off_road(p)
            })
            .count();
        k as f64 / n as f64
    }

    #[test]
    fn routes_differ_in_off_road_share() {
        let t = build("training", 1).unwrap();
        let u = build("unseen", 1).unwrap();
        let (st, su) = (off_road_share(&t), off_road_share(&u));
        assert!(st > 0.02 && st < 0.08, "training {st}");
        assert!(su > 0.4 && su < 0.6, "unseen {su}");
        assert!(build("nowhere", 1).is_err());
        assert_eq!(u.route_name, "unseen");
    }

    #[test]
    fn routes_are_clear() {
        let w = build("unseen", 1).unwrap();
        let mut hits = Vec::new();
        for k in 0..500 {
            let (p, t) = w.route.at(w.route.length * k as f64 / 500.0);
            for n in [[-t[1], t[0]], [t[1], -t[0]]] {
                w.scene.cast(p, n, 3.0, &[], 1, |_| true, &mut hits);
                assert!(hits.is_empty(), "obstacle within 3 m of the route at {p:?}");
            }
        }
    }
}
