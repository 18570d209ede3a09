//! Benchmark and verification problems shared by `facetwin bench` and the tests.

pub mod register;
pub mod report;
pub mod rom;
