//! Helpers for cross-process tests: locating binaries, watchdogs, temporary run directories.
