// Empty: python/Cargo.toml has build-dependencies only to align the features of crates
// built for the host with the workspace build (see the comment there).
fn main() {}
