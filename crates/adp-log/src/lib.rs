//! # adp-log
//!
//! The project's MCAP log format (action chunks, observed end-effector poses, gate
//! decisions), its writer, and readers for JSON and ROS 2 (CDR) encoded logs.
