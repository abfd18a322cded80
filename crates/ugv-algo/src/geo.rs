//! Planar point-in-polygon for environment regions (GeoJSON polygons with holes).

/// A polygon: an outer ring and holes, each a closed or open list of (x, y) vertices.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Polygon {
    /// Outer boundary.
    pub outer: Vec<(f64, f64)>,
    /// Holes.
    pub holes: Vec<Vec<(f64, f64)>>,
}

/// Even-odd crossing test of one ring; points exactly on an edge may go either way.
pub fn in_ring(ring: &[(f64, f64)], x: f64, y: f64) -> bool {
    let n = ring.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (xi, yi) = ring[i];
        let (xj, yj) = ring[j];
        if (yi > y) != (yj > y) {
            let xc = xi + (y - yi) * (xj - xi) / (yj - yi);
            if x < xc {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

impl Polygon {
    /// True when (x, y) is inside the outer ring and in no hole.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        in_ring(&self.outer, x, y) && !self.holes.iter().any(|h| in_ring(h, x, y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn square(x0: f64, y0: f64, s: f64) -> Vec<(f64, f64)> {
        vec![
            (x0, y0),
            (x0 + s, y0),
            (x0 + s, y0 + s),
            (x0, y0 + s),
            (x0, y0),
        ]
    }

    #[test]
    fn square_with_hole() {
        let p = Polygon {
            outer: square(0.0, 0.0, 10.0),
            holes: vec![square(4.0, 4.0, 2.0)],
        };
        assert!(p.contains(1.0, 1.0));
        assert!(!p.contains(5.0, 5.0));
        assert!(!p.contains(11.0, 5.0));
        assert!(!p.contains(-0.1, 5.0));
    }

    #[test]
    fn concave_l_shape() {
        let l = Polygon {
            outer: vec![
                (0.0, 0.0),
                (4.0, 0.0),
                (4.0, 1.0),
                (1.0, 1.0),
                (1.0, 4.0),
                (0.0, 4.0),
            ],
            holes: vec![],
        };
        assert!(l.contains(0.5, 3.0));
        assert!(l.contains(3.0, 0.5));
        assert!(!l.contains(3.0, 3.0));
    }

    proptest! {
        #[test]
        fn axis_rectangles(x0 in -50.0f64..50.0, y0 in -50.0f64..50.0, w in 0.1f64..20.0, h in 0.1f64..20.0, px in -80.0f64..80.0, py in -80.0f64..80.0) {
            let r = vec![(x0, y0), (x0 + w, y0), (x0 + w, y0 + h), (x0, y0 + h)];
            let inside = px > x0 && px < x0 + w && py > y0 && py < y0 + h;
            let on_edge = (px - x0).abs() < 1e-9 || (px - x0 - w).abs() < 1e-9 || (py - y0).abs() < 1e-9 || (py - y0 - h).abs() < 1e-9;
            if !on_edge {
                prop_assert_eq!(in_ring(&r, px, py), inside);
            }
        }
    }
}
