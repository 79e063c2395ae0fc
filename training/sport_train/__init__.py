"""Python side of sport-viz: reading the Rust-generated dataset shards, and (issue 4) training
the SPORT goal-pose model. Numpy only so far; the model code will add torch."""
