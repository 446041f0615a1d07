//! The G-map conditions ([`GMap3::is_valid`]) and the [`ValidityError`] that says which one fails.

use super::map::GMap3;

/// A G-map condition that does not hold.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ValidityError {
    /// αi(d) is out of range.
    #[error("alpha{involution}({dart}) = {image} is not a dart")]
    OutOfRange {
        /// The involution.
        involution: usize,
        /// The dart.
        dart: u32,
        /// Its image.
        image: u32,
    },
    /// αi is not an involution at `dart`.
    #[error("alpha{involution} is not an involution at dart {dart}")]
    NotInvolution {
        /// The involution.
        involution: usize,
        /// The dart.
        dart: u32,
    },
    /// αi∘αj is not an involution at `dart` (|i − j| ≥ 2).
    #[error("alpha{first} o alpha{second} is not an involution at dart {dart}")]
    CompositionNotInvolution {
        /// First involution.
        first: usize,
        /// Second involution.
        second: usize,
        /// The dart.
        dart: u32,
    },
}

impl GMap3 {
    /// Checks the G-map conditions: every αi an involution, and α0∘α2, α0∘α3, α1∘α3 involutions.
    pub fn is_valid(&self) -> Result<(), ValidityError> {
        let n = self.dart_count() as u32;
        let [a0, a1, a2, a3] = &self.alpha;
        for (i, ai) in self.alpha.iter().enumerate() {
            if let Some(d) = ai.iter().position(|&y| y >= n) {
                return Err(ValidityError::OutOfRange {
                    involution: i,
                    dart: d as u32,
                    image: ai[d],
                });
            }
        }
        // One pass: each dart's four images, then the involution and composition conditions.
        // (αi∘αj)² = id  ⇔  αi(αj(d)) = αj(αi(d)) for involutions.
        let bad = |d: usize| {
            let (x0, x1, x2, x3) = (
                a0[d] as usize,
                a1[d] as usize,
                a2[d] as usize,
                a3[d] as usize,
            );
            let du = d as u32;
            [
                a0[x0] != du,
                a1[x1] != du,
                a2[x2] != du,
                a3[x3] != du,
                a0[x2] != a2[x0],
                a0[x3] != a3[x0],
                a1[x3] != a3[x1],
            ]
        };
        for d in 0..n as usize {
            let b = bad(d);
            if b.iter().any(|&x| x) {
                let k = b.iter().position(|&x| x).unwrap_or(0);
                let dart = d as u32;
                return Err(match k {
                    0..=3 => ValidityError::NotInvolution {
                        involution: k,
                        dart,
                    },
                    4 => ValidityError::CompositionNotInvolution {
                        first: 0,
                        second: 2,
                        dart,
                    },
                    5 => ValidityError::CompositionNotInvolution {
                        first: 0,
                        second: 3,
                        dart,
                    },
                    _ => ValidityError::CompositionNotInvolution {
                        first: 1,
                        second: 3,
                        dart,
                    },
                });
            }
        }
        Ok(())
    }
}
