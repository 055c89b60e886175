//! Road layouts for generated scenarios (being written).
