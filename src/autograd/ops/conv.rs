//! The conv ops (issue 3).
