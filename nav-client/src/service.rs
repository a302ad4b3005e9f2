//! The `nav-client` service over Zenoh: the navigator's run
//! ([`sinsbench_cores::nav::NavCore`], every rule of it) under the one driver, and the
//! series file it writes as the series is produced.

pub use sinsbench_cores::nav::{NavConfig, NavCore, NavError, NavOutcome};
use sinsbench_nav::report::{SERIES_CSV_HEADER, SeriesPoint, series_csv_row};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The series file being written: the first write error is kept (the rest of the
/// series is then dropped, and the run says so).
struct SeriesFile {
    path: PathBuf,
    out: Option<std::io::BufWriter<std::fs::File>>,
    error: Option<String>,
}

impl SeriesFile {
    fn create(path: &Path) -> Self {
        let open = || -> std::io::Result<std::io::BufWriter<std::fs::File>> {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
            w.write_all(SERIES_CSV_HEADER.as_bytes())?;
            Ok(w)
        };
        let (out, error) = match open() {
            Ok(w) => (Some(w), None),
            Err(e) => (None, Some(format!("{}: {e}", path.display()))),
        };
        Self {
            path: path.to_path_buf(),
            out,
            error,
        }
    }

    fn write(&mut self, points: &[SeriesPoint]) {
        let Some(w) = &mut self.out else { return };
        for p in points {
            if let Err(e) = w.write_all(series_csv_row(p).as_bytes()) {
                self.error = Some(format!("{}: {e}", self.path.display()));
                self.out = None;
                return;
            }
        }
    }

    fn finish(mut self) -> Result<PathBuf, String> {
        if let Some(mut w) = self.out.take()
            && let Err(e) = w.flush()
        {
            self.error = Some(format!("{}: {e}", self.path.display()));
        }
        self.error.map_or(Ok(self.path), Err)
    }
}

/// Runs the navigator until the IMU stream ends, fails or a signal comes; with
/// `series_csv`, the series goes to that file as it is produced (and the outcome's
/// second part says where, or why it could not).
pub async fn run(
    mut cfg: NavConfig,
    series_csv: Option<&Path>,
    session: &zenoh::Session,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<(NavOutcome, Option<Result<PathBuf, String>>)> {
    cfg.stream_series = series_csv.is_some();
    let mut file = series_csv.map(SeriesFile::create);
    let core = NavCore::new(cfg);
    let out = sinsbench_bus::driver::run_with(session, core, shutdown, |points| {
        // A failed series write is the file's to report (the run goes on).
        if let Some(f) = &mut file {
            f.write(&points);
        }
        Ok(())
    })
    .await??;
    Ok((out, file.map(SeriesFile::finish)))
}
