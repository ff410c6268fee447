//! The basic types every stage shares, below all of them (no imports from the crate):
//! complex scalars, symmetric permutations, and the hooks (halting checks, callbacks) that
//! long computations poll.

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

/// Why a computation was asked to stop before it finished.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Halt {
    /// The caller interrupted it ([`crate::Options::interrupt`], e.g. Ctrl-C in Python).
    Interrupted,
    /// The time limit passed ([`crate::Options::time_limit`]).
    TimeLimit,
}

/// A check that long computations poll between their steps (trust-region and tCG iterations,
/// verification factorizations): `Some(reason)` asks them to stop. The default never halts.
#[derive(Clone, Default)]
pub struct HaltCheck(Option<std::sync::Arc<dyn Fn() -> Option<Halt> + Send + Sync>>);

impl HaltCheck {
    /// A check that calls `f`.
    pub fn new(f: impl Fn() -> Option<Halt> + Send + Sync + 'static) -> Self {
        HaltCheck(Some(std::sync::Arc::new(f)))
    }

    /// Whether to stop now, and why.
    pub fn poll(&self) -> Option<Halt> {
        self.0.as_ref().and_then(|f| f())
    }
}

impl std::fmt::Debug for HaltCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "HaltCheck(<check>)" } else { "HaltCheck(never)" })
    }
}

/// A caller's function kept in an options struct (shared, printed as `<callback>`).
pub struct Callback<F: ?Sized>(pub std::sync::Arc<F>);

impl<F: ?Sized> Clone for Callback<F> {
    fn clone(&self) -> Self {
        Callback(self.0.clone())
    }
}

impl<F: ?Sized> std::fmt::Debug for Callback<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("<callback>")
    }
}

// A callback is only called, never observed half-updated by the solver, so an unwinding panic
// cannot leave the solver's state broken through it (as with `AssertUnwindSafe`).
impl<F: ?Sized> std::panic::UnwindSafe for Callback<F> {}
impl<F: ?Sized> std::panic::RefUnwindSafe for Callback<F> {}
