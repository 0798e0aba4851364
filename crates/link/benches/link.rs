//! Benchmarks of the link (filled below).
fn main() {}
