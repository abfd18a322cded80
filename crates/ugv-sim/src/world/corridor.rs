//! One floor of corridors in a closed, non-convex loop: eight left and four right corners
//! counter-clockwise, so driving both ways gives left and right turns. Painted walls with
//! seams, featureless stretches, poster walls, closed doors and open doors into small rooms,
//! low trash cans against the walls and people walking.

use super::{split_segment, Rig, Walker, World, WorldKind};
use crate::rng::{hash3, unit};
use crate::route::{DriverParams, Route};
use crate::scene::{Cylinder, Material, Scene, Wall};

/// Centre line of the loop (m), counter-clockwise.
pub const CENTRE_LINE: [[f64; 2]; 12] = [
    [0.0, 0.0],
    [30.0, 0.0],
    [30.0, 12.0],
    [18.0, 12.0],
    [18.0, 24.0],
    [30.0, 24.0],
    [30.0, 36.0],
    [0.0, 36.0],
    [0.0, 20.0],
    [-10.0, 20.0],
    [-10.0, 10.0],
    [0.0, 10.0],
];

/// Half the corridor width (m).
pub const HALF_WIDTH: f64 = 1.1;
/// Wall and ceiling height (m).
pub const HEIGHT: f64 = 2.5;

/// Builds the corridor world for `seed` (doors, cans and people vary with the seed).
pub fn build(seed: u64) -> World {
    let pts: Vec<[f64; 2]> = CENTRE_LINE.to_vec();
    let route = Route::new(pts.clone());
    let n = pts.len();
    let normal = |i: usize| {
        let a = pts[i % n];
        let b = pts[(i + 1) % n];
        let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        [-(b[1] - a[1]) / l, (b[0] - a[0]) / l]
    };
    let mut walls = Vec::new();
    let mut cyls = Vec::new();
    let mut nudges = Vec::new();
    let wall = |a, b, mat| Wall {
        a,
        b,
        lo: 0.0,
        hi: HEIGHT,
        mat,
    };
    for side in [1.0f64, -1.0] {
        // Mitred offset vertices of this side's wall.
        let off: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let n0 = normal(i + n - 1);
                let n1 = normal(i);
                let p = pts[i];
                [
                    p[0] + side * HALF_WIDTH * (n0[0] + n1[0]),
                    p[1] + side * HALF_WIDTH * (n0[1] + n1[1]),
                ]
            })
            .collect();
        for i in 0..n {
            let a = off[i];
            let b = off[(i + 1) % n];
            let nn = normal(i);
            let out = [nn[0] * side, nn[1] * side];
            let leg_style = hash3(seed, 1, i as u64, (side > 0.0) as u64);
            let pieces = split_segment(a, b, 2.0);
            let np = pieces.len();
            for (k, (p0, p1)) in pieces.into_iter().enumerate() {
                let h = hash3(seed, 2, (i * 100 + k) as u64, (side > 0.0) as u64);
                let near_end = k < 2 || k + 2 >= np;
                let r = unit(h);
                let base = match leg_style % 5 {
                    0 => Material::Plain,
                    1 => Material::Poster,
                    v => Material::Wall(v as u8),
                };
                let mat = if base == Material::Poster && unit(h >> 7) < 0.5 {
                    Material::Wall(2)
                } else {
                    base
                };
                if near_end || r >= 0.25 {
                    walls.push(wall(p0, p1, mat));
                    if !near_end && r > 0.9 {
                        // A trash can against this piece; the driver keeps clear of it.
                        let c = [
                            0.5 * (p0[0] + p1[0]) - out[0] * 0.35,
                            0.5 * (p0[1] + p1[1]) - out[1] * 0.35,
                        ];
                        cyls.push(Cylinder {
                            c,
                            r: 0.22,
                            lo: 0.0,
                            hi: 0.65,
                            mat: Material::TrashCan,
                        });
                        let s = route.project(c, route_s(&route, i), 12.0);
                        nudges.push((s, -side * 0.3, 2.5));
                    }
                    continue;
                }
                // A door: 0.5 m wall, 1 m door, 0.5 m wall.
                let at = |f: f64| [p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1])];
                let (d0, d1) = (at(0.25), at(0.75));
                walls.push(wall(p0, d0, mat));
                walls.push(wall(d1, p1, mat));
                if r < 0.15 {
                    walls.push(wall(d0, d1, Material::Door));
                } else {
                    // Open door: a small room behind it.
                    let deep = |p: [f64; 2]| [p[0] + out[0] * 2.5, p[1] + out[1] * 2.5];
                    walls.push(wall(p0, deep(p0), Material::Wall(3)));
                    walls.push(wall(deep(p0), deep(p1), Material::Wall(3)));
                    walls.push(wall(deep(p1), p1, Material::Wall(3)));
                }
            }
        }
    }
    let mut walkers = Vec::new();
    for (j, leg) in [0usize, 6, 9].into_iter().enumerate() {
        let s0 = route_s(&route, leg) + 3.0;
        let a = pts[leg];
        let b = pts[(leg + 1) % n];
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() - 6.0;
        let h = hash3(seed, 3, j as u64, 0);
        walkers.push(Walker {
            s0,
            len,
            speed: 1.0 + 0.4 * unit(h),
            offset: if unit(h >> 5) < 0.5 { 0.55 } else { -0.55 },
            phase: 60.0 * unit(h >> 9),
            look: (h % 4) as u8,
        });
    }
    World {
        kind: WorldKind::Corridor,
        route_name: "loop".into(),
        scene: Scene::new(walls, cyls, Some(HEIGHT), 2.0),
        route,
        driver: DriverParams {
            v_max: 1.2,
            a_lat: 0.5,
            a_lon: 0.6,
            w_max: 1.0,
            weave: 0.12,
            alternate: true,
        },
        regions: Vec::new(),
        walkers,
        nudges,
        rig: Rig {
            lidar_z: 0.75,
            lidar_x: 0.1,
            camera_z: 0.55,
            camera_x: 0.25,
        },
        raster: Default::default(),
    }
    .finish()
}

/// Arclength at the start of centre-line leg `i`.
fn route_s(route: &Route, i: usize) -> f64 {
    let p = route.points();
    (0..i)
        .map(|k| {
            let a = p[k];
            let b = p[(k + 1) % p.len()];
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corridor_is_closed_and_the_centre_line_is_clear() {
        let w = build(1);
        let mut hits = Vec::new();
        // Looking sideways from anywhere on the centre line, a wall (or door, or room)
        // lies within a room's depth, and nothing is closer than the cans' clearance.
        let pts = w.route.points().to_vec();
        let mut s_leg = 0.0;
        let mut samples = Vec::new();
        for i in 0..pts.len() {
            let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            // Away from the corners, where the crossing corridor is open by design.
            let mut d = 2.0;
            while d < len - 2.0 {
                samples.push(s_leg + d);
                d += 0.4;
            }
            s_leg += len;
        }
        for s in samples {
            let (p, t) = w.route.at(s);
            for n in [[-t[1], t[0]], [t[1], -t[0]]] {
                w.scene
                    .cast(p, n, 50.0, &[], 8, |h| h.hi >= HEIGHT, &mut hits);
                let last = hits.last().expect("corridor leaks");
                assert!(
                    last.t <= HALF_WIDTH * 1.5 + 2.6,
                    "open at s={s}: {}",
                    last.t
                );
                assert!(hits[0].t >= 0.4, "obstacle on the centre line at s={s}");
            }
        }
        assert_eq!(w.walkers.len(), 3);
    }
}
