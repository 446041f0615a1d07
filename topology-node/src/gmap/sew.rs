//! Sewing and unsewing orbits (CGAL's `is_sewable`, `sew<I>`, `unsew<I>`).

use super::dart::DartId;
use super::error::GMapError;
use super::map::GMap3;
use super::walk::{Walk2, companion};

impl GMap3 {
    fn check(&self, d: DartId) -> Result<(), GMapError> {
        if d.index() < self.dart_count() {
            Ok(())
        } else {
            Err(GMapError::NoSuchDart {
                dart: d.0,
                darts: self.dart_count(),
            })
        }
    }

    /// Whether `sew::<I>(a, b)` would keep the map valid: the orbits of `a` and `b` under the
    /// involutions αj, |I − j| ≥ 2, have the same shape, are disjoint and are I-free.
    pub fn is_sewable<const I: usize>(&self, a: DartId, b: DartId) -> bool {
        if self.check(a).is_err() || self.check(b).is_err() || a == b {
            return false;
        }
        let (g1, g2) = companion(I);
        let mut wa = Walk2::new(a.0, g1, g2);
        let mut wb = Walk2::new(b.0, g1, g2);
        loop {
            let (x, y) = (wa.next(&self.alpha), wb.next(&self.alpha));
            if wa.phase != wb.phase {
                return false;
            }
            match (x, y) {
                (None, None) => return true,
                (Some(x), Some(y)) => {
                    let (xu, yu) = (x as usize, y as usize);
                    if x == y || self.alpha[I][xu] != x || self.alpha[I][yu] != y {
                        return false;
                    }
                    // The two orbits must not meet (a face sewn to itself).
                    if x == b.0 || y == a.0 {
                        return false;
                    }
                }
                _ => return false,
            }
        }
    }

    /// Sews the orbits of `a` and `b` by αI (CGAL's `sew<I>`): each dart of `a`'s companion orbit is
    /// linked to the dart reached from `b` by the same path.
    pub fn sew<const I: usize>(&mut self, a: DartId, b: DartId) -> Result<(), GMapError> {
        if !self.is_sewable::<I>(a, b) {
            return Err(GMapError::NotSewable {
                dimension: I,
                first: a.0,
                second: b.0,
            });
        }
        let (g1, g2) = companion(I);
        let mut wa = Walk2::new(a.0, g1, g2);
        let mut wb = Walk2::new(b.0, g1, g2);
        while let (Some(x), Some(y)) = (wa.next(&self.alpha), wb.next(&self.alpha)) {
            self.alpha[I][x as usize] = y;
            self.alpha[I][y as usize] = x;
        }
        Ok(())
    }

    /// Unsews the orbit of `d` by αI (CGAL's `unsew<I>`): for a 3-sew, the whole face.
    pub fn unsew<const I: usize>(&mut self, d: DartId) -> Result<(), GMapError> {
        self.check(d)?;
        if self.is_free::<I>(d) {
            return Err(GMapError::AlreadyFree {
                dimension: I,
                dart: d.0,
            });
        }
        let (g1, g2) = companion(I);
        let mut w = Walk2::new(d.0, g1, g2);
        while let Some(x) = w.next(&self.alpha) {
            let y = self.alpha[I][x as usize];
            self.alpha[I][y as usize] = y;
            self.alpha[I][x as usize] = x;
        }
        Ok(())
    }
}
