//! Executor benchmarks.
fn main() {}
