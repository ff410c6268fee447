//! The basic types every stage shares, below all of them (no imports from the crate):
//! complex scalars and symmetric permutations.

/// Double-precision complex numbers (faer's), the scalar of the complex representation.
pub use faer::c64;

/// A symmetric permutation: `fwd[new] = old`, `inv[old] = new`.
#[derive(Clone, Debug)]
pub struct Permutation {
    /// New index to old index.
    pub fwd: Vec<usize>,
    /// Old index to new index.
    pub inv: Vec<usize>,
}

impl Permutation {
    /// From the new-to-old map.
    pub fn from_fwd(fwd: Vec<usize>) -> Self {
        let mut inv = vec![0; fwd.len()];
        for (new, &old) in fwd.iter().enumerate() {
            inv[old] = new;
        }
        Permutation { fwd, inv }
    }
}
