//! Placeholder: filled in by the selector work (SPEC §5–7).
