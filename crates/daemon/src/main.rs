//! `quadd` binary.
fn main() {}
