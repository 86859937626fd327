//! The replay server of capture.
