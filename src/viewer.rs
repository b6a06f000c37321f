//! Rerun logging (placeholder until the viewer commit lands).
