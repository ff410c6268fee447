//! Small linear-algebra building blocks shared by the numerical modules.

pub use faer::c64;
