//! The sampling ops (issue 3).
