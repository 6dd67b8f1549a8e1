//! Empty: the crate exists only for the dependency features its manifest turns on (see there).
