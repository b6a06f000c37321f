//! Lyapunov functions (17) and (46) (placeholder until the viewer commit lands).
