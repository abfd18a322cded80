//! `build-dataset --ingest`: one drive's raw logs → its drive store and a dataset, in one run.
//!
//! Run one after the other, `ingest`'s wall time is the sha256 of every input byte on one
//! core (the provenance `drive.json` records), with the other core idle once the messages are
//! parsed; `build-dataset` then decodes on both. Here the samples are made from the staged
//! store while the inputs are still being hashed, and the store is published (with its
//! hashes) before the dataset's manifest, which records the published `drive.json`. The two
//! outputs are byte for byte those of `ingest` then `build-dataset` with the same arguments.

use indicatif::ProgressBar;

use crate::stages::dataset::{self, BuildError, BuildOutcome, BuildRequest, Staged, StagedError};
use crate::stages::ingest::{self, IngestError, IngestOutcome, IngestRequest};

/// Either stage's error.
#[derive(Debug, thiserror::Error)]
pub enum FromLogsError {
    /// Ingesting the logs failed (nothing of the store or the dataset is left).
    #[error("ingesting into {}: {source}", store.display())]
    Ingest {
        /// The drive store.
        store: std::path::PathBuf,
        /// Why.
        #[source]
        source: IngestError,
    },
    /// Building the dataset failed (the store is published only once every sample is made).
    #[error(transparent)]
    Build(#[from] BuildError),
}

/// Ingests `ingest` and builds `build` (whose drives include `ingest.out`) in one run.
pub fn run(
    ingest: &IngestRequest<'_>,
    build: &BuildRequest,
    bar: &ProgressBar,
) -> Result<(IngestOutcome, BuildOutcome), FromLogsError> {
    let ingest_err = |source| FromLogsError::Ingest {
        store: ingest.out.to_path_buf(),
        source,
    };
    if !build.drives.iter().any(|d| d.dir == ingest.out) {
        return Err(BuildError::Config(format!(
            "the drives to build from do not include the store being ingested ({})",
            ingest.out.display()
        ))
        .into());
    }
    let pending = ingest::begin(ingest, bar).map_err(ingest_err)?;
    bar.finish_and_clear();
    let staged = pending.staged().to_path_buf();
    let mut published = None;
    let built = dataset::build_staged(
        build,
        Staged {
            dir: ingest.out,
            staged: &staged,
            publish: || -> Result<(), IngestError> {
                published = Some(pending.finish()?);
                Ok(())
            },
        },
    );
    match built {
        Ok(o) => Ok((published.expect("published before the manifest"), o)),
        Err(StagedError::Build(e)) => Err(e.into()),
        Err(StagedError::Publish(e)) => Err(ingest_err(e)),
    }
}
