//! The application layer: what `facetwin` does, as typed requests and results, under both front
//! ends. The command line (`cli`) parses arguments into these requests and prints their results;
//! the server (`server`) fills them from JSON jobs and streams their progress. Neither front end
//! imports the other, and no stage imports this layer.
//!
//! * [`solve`]: solve a deck, a scenario, or a sweep of one scenario input; write the results.
//! * [`train`]: train a ROM from full solves (one machine, shards, merge).
//! * [`fit`]: read a patient (skin scan or CT) and fit a face model to it.

pub mod bench;
pub mod fit;
pub mod solve;
pub mod train;
