//! The on-disk dataset format (being written).
