//! `[reference]` and `[references.*]`: the reference trajectories, validated (used by the
//! validation proper and by the formation generator, which places robots around leader 1).

use nalgebra::Vector2;

use super::diagnostics::Ctx;
use super::file;
use super::{ScenarioError, vec2};
use crate::reference::{Spline, Trajectory, UnicycleSegment};

/// Builds a reference trajectory from its section (`prefix` names it in messages).
pub(super) fn reference_trajectory(
    ctx: &Ctx,
    prefix: &str,
    r: &file::ReferenceSection,
) -> Result<Trajectory, ScenarioError> {
    Ok(match r {
        file::ReferenceSection::Unicycle { start, segments } => {
            if segments.is_empty() {
                return Err(ctx.err(&format!("{prefix}.segments"), "needs at least one segment"));
            }
            let mut segs = Vec::with_capacity(segments.len());
            for (k, s) in segments.iter().enumerate() {
                let d = match s.duration_secs {
                    Some(d) => ctx.positive(&format!("{prefix}.segments[{k}].duration_secs"), d)?,
                    None if k + 1 == segments.len() => f64::INFINITY,
                    None => {
                        return Err(ctx.err(
                            &format!("{prefix}.segments[{k}]"),
                            "only the last segment may omit duration_secs",
                        ));
                    }
                };
                segs.push(UnicycleSegment {
                    duration_secs: d,
                    speed: s.speed_mps,
                    turn_rate: s.turn_rate_radps,
                });
            }
            Trajectory::unicycle(*start, &segs)
        }
        file::ReferenceSection::Lemniscate {
            centre_m,
            half_width_m,
            height_m,
            period_secs,
            rotation_rad,
        } => Trajectory::Lemniscate {
            centre: vec2(*centre_m),
            half_width: ctx.positive(&format!("{prefix}.half_width_m"), *half_width_m)?,
            half_height: ctx.positive(&format!("{prefix}.height_m"), *height_m)?,
            angular_freq: 2.0 * std::f64::consts::PI
                / ctx.positive(&format!("{prefix}.period_secs"), *period_secs)?,
            rotation: *rotation_rad,
        },
        file::ReferenceSection::Waypoints { points } => {
            if points.len() < 2 {
                return Err(ctx.err(&format!("{prefix}.points"), "needs at least two waypoints"));
            }
            for k in 1..points.len() {
                if points[k][0] <= points[k - 1][0] {
                    return Err(ctx.err(
                        &format!("{prefix}.points[{k}]"),
                        format!(
                            "time {} s does not follow {} s; waypoint times must increase strictly",
                            points[k][0],
                            points[k - 1][0]
                        ),
                    ));
                }
            }
            Trajectory::Spline(Spline::new(
                points.iter().map(|p| p[0]).collect(),
                points.iter().map(|p| Vector2::new(p[1], p[2])).collect(),
            ))
        }
    })
}
