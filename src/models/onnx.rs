//! [`Model`] on tract: the ONNX graph is loaded once, its inputs checked against the
//! contract, fixed to a batch of [`BATCH`] and optimised; the plan is shared by all threads.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid as _;

use super::contract::{Contract, CONTRACT_KEY};
use super::{Model, ModelError, BATCH};

/// An optimised tract plan and its contract.
pub struct TractModel {
    path: PathBuf,
    contract: Contract,
    plan: Arc<TypedSimplePlan>,
    /// Idle run states: a state keeps its intermediate tensors between runs, so a thread
    /// takes one instead of allocating every activation again for each batch.
    states: std::sync::Mutex<Vec<TypedSimpleState>>,
}

impl std::fmt::Debug for TractModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TractModel")
            .field("path", &self.path)
            .field("network", &self.contract.network)
            .finish()
    }
}

/// A dimension as the graph declares it: a number, or a symbol such as the batch axis.
fn dim_text(d: &TDim) -> String {
    d.to_i64().map_or_else(|_| d.to_string(), |v| v.to_string())
}

impl TractModel {
    /// Loads `path`, reads and checks its contract, and optimises the graph for [`BATCH`].
    pub fn load(path: &Path) -> Result<TractModel, ModelError> {
        let load_err = |detail: String| ModelError::Load {
            path: path.to_path_buf(),
            detail,
        };
        let contract_err = |detail: String| ModelError::Contract {
            path: path.to_path_buf(),
            detail,
        };
        if !path.is_file() {
            return Err(load_err("no such model file".into()));
        }
        let mut model = onnx()
            .model_for_path(path)
            .map_err(|e| load_err(format!("not an ONNX model tract can read: {e:#}")))?;
        let key = format!("onnx.metadata_props.{CONTRACT_KEY}");
        let text = model
            .properties
            .get(&key)
            .and_then(|t| t.as_plain_ram()?.to_scalar::<String>().ok().cloned())
            .ok_or_else(|| {
                contract_err(format!(
                    "no `{CONTRACT_KEY}` in the model's metadata: ugvdata runs models exported by examples/train/ (docs/models.md)"
                ))
            })?;
        let contract = Contract::parse(&text).map_err(contract_err)?;
        let outlets = model
            .input_outlets()
            .map_err(|e| load_err(e.to_string()))?
            .to_vec();
        if outlets.len() != contract.inputs.len() {
            return Err(contract_err(format!(
                "the graph has {} inputs, the contract {}",
                outlets.len(),
                contract.inputs.len()
            )));
        }
        for (i, (outlet, spec)) in outlets.iter().zip(&contract.inputs).enumerate() {
            let name = model.node(outlet.node).name.clone();
            if name != spec.name {
                return Err(contract_err(format!(
                    "input {i} is `{name}` in the graph, `{}` in the contract",
                    spec.name
                )));
            }
            let want = spec.sample_dims().unwrap_or_default();
            let fact = model.input_fact(i).map_err(|e| load_err(e.to_string()))?;
            if let Some(dims) = fact.shape.concretize() {
                let found: Vec<String> = dims.iter().map(dim_text).collect();
                let matches = dims.len() == want.len() + 1
                    && dims[1..]
                        .iter()
                        .zip(&want)
                        .all(|(d, w)| d.to_i64().is_ok_and(|v| v as usize == *w));
                if !matches {
                    return Err(contract_err(format!(
                        "input `{name}`: the contract expects N×{}, the graph takes [{}]",
                        want.iter()
                            .map(|d| d.to_string())
                            .collect::<Vec<_>>()
                            .join("×"),
                        found.join(", ")
                    )));
                }
            }
            let mut shape = vec![BATCH];
            shape.extend(&want);
            model
                .set_input_fact(i, f32::fact(&shape).into())
                .map_err(|e| load_err(format!("input `{name}`: {e:#}")))?;
        }
        let plan = model
            .into_optimized()
            .and_then(|m| m.into_runnable())
            .map_err(|e| load_err(format!("cannot prepare the graph: {e:#}")))?;
        Ok(TractModel {
            path: path.to_path_buf(),
            contract,
            plan,
            states: std::sync::Mutex::new(Vec::new()),
        })
    }
}

impl Model for TractModel {
    fn contract(&self) -> &Contract {
        &self.contract
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn run_batch(&self, inputs: &[Vec<f32>]) -> Result<Vec<f32>, ModelError> {
        let run_err = |detail: String| ModelError::Run {
            path: self.path.clone(),
            detail,
        };
        let mut tensors: TVec<TValue> = tvec![];
        for (i, v) in inputs.iter().enumerate() {
            let mut shape = vec![BATCH];
            shape.extend(self.contract.inputs[i].sample_dims().unwrap_or_default());
            let t = Tensor::from_shape(&shape, v).map_err(|e| run_err(format!("{e:#}")))?;
            tensors.push(t.into());
        }
        let idle = self.states.lock().ok().and_then(|mut v| v.pop());
        let mut state = match idle {
            Some(s) => s,
            None => self.plan.spawn().map_err(|e| run_err(format!("{e:#}")))?,
        };
        let out = state.run(tensors).map_err(|e| run_err(format!("{e:#}")))?;
        if let Ok(mut v) = self.states.lock() {
            v.push(state);
        }
        let view = out[0]
            .to_plain_array_view::<f32>()
            .map_err(|e| run_err(format!("{e:#}")))?;
        let v: Vec<f32> = view.iter().copied().collect();
        if v.len() != BATCH * self.output_len() {
            return Err(run_err(format!(
                "output `{}` has {} values, expected {}",
                self.contract.outputs[0].name,
                v.len(),
                BATCH * self.output_len()
            )));
        }
        Ok(v)
    }
}
