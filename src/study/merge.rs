//! `flotilla study merge OUT DIR...`: the parts of a sharded study (one folder per
//! `--shard K/N`) into the `runs.csv`, `summary.csv` and `timing.csv` a one-machine study
//! writes.
//!
//! The parts must come from the same study file on the same base scenario (the SHA-256 of
//! both in each part's `study.json`), and every run of the study must be in exactly one part;
//! otherwise the merge is refused, naming the parts or the runs, and nothing is written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::StudyError;
use super::manifest::{Manifest, Shard};
use super::runner::write_tables_from;

/// `3, 7-9, 12` for a sorted list (at most `limit` pieces, then `and N more`).
pub fn ranges(runs: &[u64], limit: usize) -> String {
    let mut pieces = Vec::new();
    let mut i = 0;
    while i < runs.len() {
        let mut j = i;
        while j + 1 < runs.len() && runs[j + 1] == runs[j] + 1 {
            j += 1;
        }
        pieces.push(if i == j {
            runs[i].to_string()
        } else {
            format!("{}-{}", runs[i], runs[j])
        });
        i = j + 1;
    }
    let n = pieces.len();
    if n > limit {
        pieces.truncate(limit);
        pieces.push(format!("and {} more", n - limit));
    }
    pieces.join(", ")
}

/// The complete runs in a part folder.
fn runs_in(dir: &Path) -> Vec<u64> {
    let mut out: Vec<u64> = std::fs::read_dir(dir.join("runs"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let k: u64 = name.parse().ok()?;
            e.path().join("rows.csv").is_file().then_some(k)
        })
        .collect();
    out.sort_unstable();
    out
}

/// Merges `parts` into `out` (figures too with `plots`); returns the files written.
pub fn merge(out: &Path, parts: &[PathBuf], plots: bool) -> Result<Vec<PathBuf>, StudyError> {
    if parts.is_empty() {
        return Err(StudyError::Refused(
            "merge: name at least one part folder".into(),
        ));
    }
    if out.join("study.json").exists() {
        return Err(StudyError::Refused(format!(
            "merge: {} already holds a study; choose another folder",
            out.display()
        )));
    }
    if out.exists() && !out.is_dir() {
        return Err(StudyError::Refused(format!(
            "merge: {} exists and is not a folder",
            out.display()
        )));
    }
    let manifests = parts
        .iter()
        .map(|p| Manifest::read(p))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &manifests[0];
    for (m, p) in manifests.iter().zip(parts).skip(1) {
        if m.study_sha256 != first.study_sha256 || m.scenario_sha256 != first.scenario_sha256 {
            return Err(StudyError::Refused(format!(
                "merge: {} and {} are parts of different studies (study file SHA-256 {} vs {}, base scenario {} vs {})",
                parts[0].display(),
                p.display(),
                &first.study_sha256[..12.min(first.study_sha256.len())],
                &m.study_sha256[..12.min(m.study_sha256.len())],
                &first.scenario_sha256[..12.min(first.scenario_sha256.len())],
                &m.scenario_sha256[..12.min(m.scenario_sha256.len())],
            )));
        }
    }
    let mut owner: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (i, p) in parts.iter().enumerate() {
        for k in runs_in(p) {
            owner.entry(k).or_default().push(i);
        }
    }
    let total = first.total_runs;
    let dup: Vec<(u64, &Vec<usize>)> = owner
        .iter()
        .filter(|(_, v)| v.len() > 1)
        .map(|(&k, v)| (k, v))
        .collect();
    if !dup.is_empty() {
        let list: Vec<u64> = dup.iter().map(|d| d.0).collect();
        let (k, v) = dup[0];
        return Err(StudyError::Refused(format!(
            "merge: {} run(s) are in more than one part: runs {} (run {k} is in {})",
            dup.len(),
            ranges(&list, 20),
            v.iter()
                .map(|&i| parts[i].display().to_string())
                .collect::<Vec<_>>()
                .join(" and ")
        )));
    }
    let extra: Vec<u64> = owner.keys().copied().filter(|&k| k >= total).collect();
    if !extra.is_empty() {
        return Err(StudyError::Refused(format!(
            "merge: runs {} do not exist in a study of {total} runs",
            ranges(&extra, 20)
        )));
    }
    let missing: Vec<u64> = (0..total).filter(|k| !owner.contains_key(k)).collect();
    if !missing.is_empty() {
        return Err(StudyError::Refused(format!(
            "merge: {} of {total} runs are in no part: runs {} (finish the shard with --resume, or name its folder)",
            missing.len(),
            ranges(&missing, 20)
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| StudyError::output(out, e))?;
    let mut meta = first.clone();
    meta.shard = Shard::default();
    let mp = out.join("study.json");
    crate::recording::write_json(&mp, &meta).map_err(|e| StudyError::output(&mp, e))?;
    let (mut files, _) = write_tables_from(
        &meta,
        owner.iter().map(|(&k, v)| (k, parts[v[0]].clone())),
        out,
        plots,
    )?;
    files.insert(0, mp);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::ranges;

    #[test]
    fn ranges_compress() {
        assert_eq!(ranges(&[3, 7, 8, 9, 12], 10), "3, 7-9, 12");
        assert_eq!(ranges(&[1, 3, 5], 2), "1, 3, and 1 more");
        assert_eq!(ranges(&[], 2), "");
    }
}
