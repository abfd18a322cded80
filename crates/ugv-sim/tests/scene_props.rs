//! Property: the grid traversal finds exactly the hits a brute-force test of every object
//! finds, nearest first, up to the first blocking one, for random scenes and rays.

use proptest::prelude::*;
use ugv_sim::scene::{hit_cylinder, hit_wall, Cylinder, Hit, Material, Scene, Wall};

fn brute(s: &Scene, o: [f64; 2], d: [f64; 2], max_t: f64, block: f64) -> Vec<f64> {
    let mut all: Vec<Hit> = s.walls.iter().filter_map(|w| hit_wall(w, o, d)).collect();
    all.extend(s.cylinders.iter().filter_map(|c| hit_cylinder(c, o, d)));
    all.retain(|h| h.t < max_t);
    all.sort_by(|a, b| a.t.total_cmp(&b.t));
    let mut out = Vec::new();
    for h in all {
        out.push(h.t);
        if h.hi >= block {
            break;
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn grid_equals_brute_force(
        walls in prop::collection::vec((-30.0..30.0f64, -30.0..30.0f64, -30.0..30.0f64, -30.0..30.0f64, 0.3..4.0f64), 0..25),
        cyls in prop::collection::vec((-30.0..30.0f64, -30.0..30.0f64, 0.1..2.0f64, 0.3..4.0f64), 0..25),
        cell in 0.7..6.0f64,
        ox in -60.0..60.0f64, oy in -60.0..60.0f64, ang in 0.0..std::f64::consts::TAU,
        max_t in 1.0..150.0f64,
    ) {
        let walls: Vec<Wall> = walls.into_iter().map(|(ax, ay, bx, by, hi)| Wall { a: [ax, ay], b: [bx, by], lo: 0.0, hi, mat: Material::Plain }).collect();
        let cyls: Vec<Cylinder> = cyls.into_iter().map(|(x, y, r, hi)| Cylinder { c: [x, y], r, lo: 0.0, hi, mat: Material::Tree }).collect();
        let s = Scene::new(walls, cyls, None, cell);
        let o = [ox, oy];
        let d = [ang.cos(), ang.sin()];
        let block = 2.5;
        let mut hits = Vec::new();
        s.cast(o, d, max_t, &[], 64, |h| h.hi >= block, &mut hits);
        let got: Vec<f64> = hits.iter().map(|h| h.t).collect();
        let want = brute(&s, o, d, max_t, block);
        prop_assert_eq!(got.len(), want.len(), "got {:?} want {:?}", got, want);
        for (g, w) in got.iter().zip(&want) {
            prop_assert!((g - w).abs() < 1e-9, "got {:?} want {:?}", got, want);
        }
    }
}
