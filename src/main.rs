mod plots;
fn main() {}
