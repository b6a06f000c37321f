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
use super::runner::{build_tables, write_tables};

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

/// The complete runs in a part folder (runs `k < total` only are counted; others are named).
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

fn short(h: &str) -> &str {
    h.get(..12).unwrap_or(h)
}

/// Merges `parts` into `out` (figures too with `plots`); returns the files written.
///
/// Every input is checked before anything is written: each part's `study.json` (read within a
/// size limit) is of this flotilla version and of the same study, base scenario, run count,
/// plants and axes as the first; the run count is within [`super::MAX_RUNS_ALLOWED`]; every
/// run is in exactly one part, and its `rows.csv` is a study's (one row per plant, of that run).
/// `out` must be new or empty (as for `flotilla study`), and is locked while the merge writes.
/// The tables are written as `NAME.partial` and renamed, `study.json` last; when a write fails,
/// what the merge wrote is removed again, so the merge can be retried.
pub fn merge(out: &Path, parts: &[PathBuf], plots: bool) -> Result<Vec<PathBuf>, StudyError> {
    if parts.is_empty() {
        return Err(StudyError::Refused(
            "merge: name at least one part folder".into(),
        ));
    }
    let check_out = |locked: bool| -> Result<(), StudyError> {
        if out.exists() && !out.is_dir() {
            return Err(StudyError::Refused(format!(
                "merge: {} exists and is not a folder",
                out.display()
            )));
        }
        if !locked && let Some(e) = super::lock::held_elsewhere(out, "merge:") {
            return Err(e);
        }
        if out.join("study.json").exists() {
            return Err(StudyError::Refused(format!(
                "merge: {} already holds a study; choose another folder",
                out.display()
            )));
        }
        if out.is_dir() && super::lock::holds_anything(out) {
            return Err(StudyError::Refused(format!(
                "merge: {}: the folder is not empty and holds no study; choose an empty or new folder",
                out.display()
            )));
        }
        Ok(())
    };
    check_out(false)?;
    let manifests = parts
        .iter()
        .map(|p| Manifest::read(p))
        .collect::<Result<Vec<_>, _>>()?;
    for (m, p) in manifests.iter().zip(parts) {
        m.check_version(p, "merge:")?;
    }
    let first = &manifests[0];
    for (m, p) in manifests.iter().zip(parts).skip(1) {
        if m.study_sha256 != first.study_sha256 || m.scenario_sha256 != first.scenario_sha256 {
            return Err(StudyError::Refused(format!(
                "merge: {} and {} are parts of different studies (study file SHA-256 {} vs {}, base scenario {} vs {})",
                parts[0].display(),
                p.display(),
                short(&first.study_sha256),
                short(&m.study_sha256),
                short(&first.scenario_sha256),
                short(&m.scenario_sha256),
            )));
        }
        let same = m.total_runs == first.total_runs
            && m.plants == first.plants
            && m.axes == first.axes
            && m.samples == first.samples
            && m.paired == first.paired
            && m.format == first.format;
        if !same {
            return Err(StudyError::Refused(format!(
                "merge: {} and {} have the same study file but their study.json differ (runs {} vs {}, plants {:?} vs {:?}, or the axes); a study.json was edited",
                parts[0].display(),
                p.display(),
                first.total_runs,
                m.total_runs,
                first.plants,
                m.plants
            )));
        }
    }
    let total = first.total_runs;
    if total > super::MAX_RUNS_ALLOWED {
        return Err(StudyError::Refused(format!(
            "merge: {}: study.json says {total} runs, more than any study may have ({})",
            parts[0].display(),
            super::MAX_RUNS_ALLOWED
        )));
    }
    let mut owner: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (i, p) in parts.iter().enumerate() {
        for k in runs_in(p) {
            owner.entry(k).or_default().push(i);
        }
    }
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
    // owner's keys are all < total: the missing runs are total − keys, listed up to 200
    let n_missing = total - owner.len() as u64;
    if n_missing > 0 {
        let mut missing = Vec::new();
        let mut k = 0;
        while k < total && missing.len() < 200 {
            if !owner.contains_key(&k) {
                missing.push(k);
            }
            k += 1;
        }
        return Err(StudyError::Refused(format!(
            "merge: {n_missing} of {total} runs are in no part: runs {}{} (finish the shard with --resume, or name its folder)",
            ranges(&missing, 20),
            if n_missing > missing.len() as u64 {
                ", …"
            } else {
                ""
            }
        )));
    }
    let mut meta = first.clone();
    meta.shard = Shard::default();
    // every run's rows are read and checked, and the tables made, before anything is written
    let (files, table) = write_tables_input(&meta, &owner, parts)?;
    let created = !out.exists();
    std::fs::create_dir_all(out).map_err(|e| StudyError::output(out, e))?;
    let lock = super::lock::FolderLock::acquire(out, "merge:")?;
    check_out(true)?;
    let mp = out.join("study.json");
    let written = write_tables(&meta, &files, &table, out, plots).and_then(|mut w| {
        crate::recording::write_json(&mp, &meta).map_err(|e| StudyError::output(&mp, e))?;
        w.insert(0, mp.clone());
        Ok(w)
    });
    match written {
        Ok(w) => Ok(w),
        Err(e) => {
            // leave OUT as it was: nothing of this merge stays
            for (name, _) in &files {
                let p = out.join(name);
                let _ = std::fs::remove_file(&p);
                let _ = std::fs::remove_file(crate::recording::partial_path(&p));
            }
            let _ = std::fs::remove_file(&mp);
            let _ = std::fs::remove_file(crate::recording::partial_path(&mp));
            if plots {
                let _ = std::fs::remove_dir_all(out.join("plots"));
            }
            if created {
                drop(lock);
                let _ = std::fs::remove_file(out.join(super::lock::LOCK_FILE));
                let _ = std::fs::remove_dir(out);
            }
            Err(e)
        }
    }
}

/// The merged tables, or the refusal naming the part and run whose files are not a study's.
fn write_tables_input(
    meta: &Manifest,
    owner: &BTreeMap<u64, Vec<usize>>,
    parts: &[PathBuf],
) -> Result<super::runner::Tables, StudyError> {
    build_tables(meta, owner.iter().map(|(&k, v)| (k, parts[v[0]].clone())))
        .map_err(|e| StudyError::Refused(format!("merge: {e}")))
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
