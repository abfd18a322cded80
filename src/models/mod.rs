//! Trained models run offline: ONNX files with a contract in their metadata, run by tract
//! (pure Rust, built by cargo alone). [`Model`] is the extension point: another runtime is
//! another implementation of it. Batches are fixed-size and padded, so a sample's output
//! does not depend on which thread ran it or what else was in its batch.

pub mod contract;
pub mod input;
pub mod onnx;
pub mod split;

use std::path::{Path, PathBuf};

pub use contract::{Contract, Task};
pub use onnx::{Inference, TractModel};

/// Samples per inference call (the last batch of a run is padded with zeros). One: tract
/// runs a 3×3 convolution of a single-sample graph through lazy im2col (no patch matrix in
/// memory) and a batched one through an eager patch matrix, which was most of the work on
/// these few-channel layers; one sample a call was 1.45× faster for evaluate-steering and
/// 2.2× for classify, with a seventh of classify's memory (docs/performance.md).
pub const BATCH: usize = 1;

/// Why a model cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file cannot be read or is not ONNX tract can load.
    #[error("{}: {detail}", path.display())]
    Load {
        /// The model file.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
    /// The contract is missing, malformed, or does not match the graph.
    #[error("{}: {detail}", path.display())]
    Contract {
        /// The model file.
        path: PathBuf,
        /// What does not match, naming the input and both shapes.
        detail: String,
    },
    /// The model is for another task than the command's.
    #[error("{}: a {found:?} model, but this command needs a {expected:?} model", path.display())]
    Task {
        /// The model file.
        path: PathBuf,
        /// What the command needs.
        expected: Task,
        /// What the contract says.
        found: Task,
    },
    /// Inference failed.
    #[error("{}: inference: {detail}", path.display())]
    Run {
        /// The model file.
        path: PathBuf,
        /// tract's message.
        detail: String,
    },
}

/// A loaded model: run a batch of [`BATCH`] samples, inputs in the contract's order.
pub trait Model: Send + Sync {
    /// The model's contract.
    fn contract(&self) -> &Contract;
    /// The file it came from.
    fn path(&self) -> &Path;
    /// Runs one full batch: `inputs[i]` holds BATCH × the i-th input's sample size values;
    /// returns the first output, BATCH × its sample size values.
    fn run_batch(&self, inputs: &[Vec<f32>]) -> Result<Vec<f32>, ModelError>;

    /// Runs one batch once per mask (`mask[i]`: input `i` zeroed, as a failed sensor) and
    /// returns one output per mask. This default runs the whole graph each time.
    fn run_batch_masked(
        &self,
        inputs: &[Vec<f32>],
        masks: &[Vec<bool>],
    ) -> Result<Vec<Vec<f32>>, ModelError> {
        whole_per_mask(self, inputs, masks)
    }

    /// Values per sample of input `i`.
    fn input_len(&self, i: usize) -> usize {
        self.contract().inputs[i]
            .sample_dims()
            .map(|d| d.iter().product())
            .unwrap_or(0)
    }

    /// Values per sample of the first output.
    fn output_len(&self) -> usize {
        self.contract().outputs[0]
            .sample_dims()
            .map(|d| d.iter().product())
            .unwrap_or(0)
    }
}

/// Runs the whole model once per mask, the masked inputs replaced by zeros (what
/// [`Model::run_batch_masked`] does unless a model can share work across masks).
pub fn whole_per_mask<M: Model + ?Sized>(
    model: &M,
    inputs: &[Vec<f32>],
    masks: &[Vec<bool>],
) -> Result<Vec<Vec<f32>>, ModelError> {
    masks
        .iter()
        .map(|m| {
            if !m.iter().any(|&z| z) {
                return model.run_batch(inputs);
            }
            let zeroed: Vec<Vec<f32>> = inputs
                .iter()
                .zip(m)
                .map(|(v, &z)| if z { vec![0.0; v.len()] } else { v.clone() })
                .collect();
            model.run_batch(&zeroed)
        })
        .collect()
}

/// Keeps freed activation buffers in the heap for reuse. The CLI fixes glibc's mmap
/// threshold at 128 KiB (tune_malloc), so every intermediate tensor of a network (megabytes)
/// was a fresh mmap, zeroed by the kernel, and a munmap: a third of the time in system calls.
/// A command that runs a model raises the threshold; only the model's buffers are that size.
fn keep_large_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter (it takes the allocator's own lock).
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 64 << 20);
    }
}

/// Loads an ONNX model for `task`.
pub fn load(path: &Path, task: Task) -> Result<TractModel, ModelError> {
    keep_large_buffers();
    let m = TractModel::load(path)?;
    if m.contract().task != task {
        return Err(ModelError::Task {
            path: path.to_path_buf(),
            expected: task,
            found: m.contract().task,
        });
    }
    Ok(m)
}

/// Runs `n` samples through `model` in batches of [`BATCH`], in parallel (rayon): `fill(i,
/// inputs)` writes sample `i`'s values into one slice per input. Returns `n` × output values.
pub fn run_all<F>(model: &dyn Model, n: usize, fill: F) -> Result<Vec<f32>, ModelError>
where
    F: Fn(usize, &mut [&mut [f32]]) -> Result<(), ModelError> + Sync,
{
    let none = vec![false; model.contract().inputs.len()];
    let mut out = run_all_masked(model, n, &[none], fill)?;
    Ok(out.remove(0))
}

/// [`run_all`] under several masks at once (`masks[m][i]`: input `i` zeroed in run `m`):
/// each sample is filled once and the model runs it under every mask
/// ([`Model::run_batch_masked`]). Returns per mask `n` × output values.
pub fn run_all_masked<F>(
    model: &dyn Model,
    n: usize,
    masks: &[Vec<bool>],
    fill: F,
) -> Result<Vec<Vec<f32>>, ModelError>
where
    F: Fn(usize, &mut [&mut [f32]]) -> Result<(), ModelError> + Sync,
{
    use rayon::prelude::*;
    let lens: Vec<usize> = (0..model.contract().inputs.len())
        .map(|i| model.input_len(i))
        .collect();
    let out_len = model.output_len();
    // Input buffers are reused across the batches a worker takes (map_init), and zeroed
    // before each: a padded tail is zeros, never stale values.
    let batches: Vec<Vec<Vec<f32>>> = (0..n.div_ceil(BATCH))
        .into_par_iter()
        .map_init(
            || {
                lens.iter()
                    .map(|l| vec![0.0f32; l * BATCH])
                    .collect::<Vec<_>>()
            },
            |inputs, b| {
                for v in inputs.iter_mut() {
                    v.fill(0.0);
                }
                for k in 0..BATCH {
                    let i = b * BATCH + k;
                    if i >= n {
                        break;
                    }
                    let mut slices: Vec<&mut [f32]> = inputs
                        .iter_mut()
                        .zip(&lens)
                        .map(|(v, l)| &mut v[k * l..(k + 1) * l])
                        .collect();
                    fill(i, &mut slices)?;
                }
                let outs = model.run_batch_masked(inputs, masks)?;
                let used = (n - b * BATCH).min(BATCH);
                Ok(outs
                    .into_iter()
                    .map(|o| o[..used * out_len].to_vec())
                    .collect())
            },
        )
        .collect::<Result<_, ModelError>>()?;
    Ok((0..masks.len())
        .map(|m| batches.iter().flat_map(|b| b[m].iter().copied()).collect())
        .collect())
}
