//! Empty: it exists so that cargo reads the `[build-dependencies]` of the manifest, whose only
//! purpose is the features they turn on for the host's build.

fn main() {}
