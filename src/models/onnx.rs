//! [`Model`] on tract: the ONNX graph is loaded once, its inputs checked against the
//! contract, fixed to a batch of [`BATCH`] and optimised; the plan is shared by all threads.
//! A graph with per-sensor branches is also cut at its fusion ([`split`]) so that runs
//! under several masks share each trunk's work.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid as _;

use serde::Serialize;
use tract_onnx::pb;

use super::contract::{Contract, CONTRACT_KEY};
use super::{split, Model, ModelError, BATCH};

/// An optimised tract plan and its idle run states.
struct Runner {
    plan: Arc<TypedSimplePlan>,
    /// Idle run states: a state keeps its intermediate tensors between runs, so a thread
    /// takes one instead of allocating every activation again for each batch.
    states: std::sync::Mutex<Vec<TypedSimpleState>>,
}

impl Runner {
    fn new(model: TypedModel) -> TractResult<Runner> {
        Ok(Runner {
            plan: model.into_runnable()?,
            states: std::sync::Mutex::new(Vec::new()),
        })
    }

    fn run(&self, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let idle = self.states.lock().ok().and_then(|mut v| v.pop());
        let mut state = match idle {
            Some(s) => s,
            None => self.plan.spawn()?,
        };
        let out = state.run(inputs)?;
        if let Ok(mut v) = self.states.lock() {
            v.push(state);
        }
        Ok(out)
    }
}

/// One sensor's trunk: its input alone, to the tensors the fusion reads.
struct Trunk {
    /// The graph input it reads.
    input: usize,
    runner: Runner,
    /// Its outputs for a batch of zeros (a failed sensor), computed once.
    zero: TVec<TValue>,
}

/// The graph cut at its fusion ([`split`]): per-sensor trunks and the head.
struct Factored {
    trunks: Vec<Trunk>,
    head: Runner,
}

/// How a model runs a batch under several input masks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Inference {
    /// Whether the per-sensor trunks run once per sample and only the head once per mask.
    pub trunks_shared: bool,
    /// The graph inputs that have a trunk of their own (when shared).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub trunks: Vec<String>,
    /// Largest |split − whole graph| on the load-time check batch (when shared).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub check_max_abs_diff: Option<f32>,
    /// Why the whole graph runs for every mask instead (when not shared).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// Tolerance of the load-time check, relative to max(1, |output|): differences of the
/// order of float rounding (tract fuses across the cut differently) pass, a wrong cut not.
const CHECK_TOLERANCE: f32 = 1e-4;

/// An optimised tract plan and its contract.
pub struct TractModel {
    path: PathBuf,
    contract: Contract,
    whole: Runner,
    factored: Option<Factored>,
    inference: Inference,
}

impl std::fmt::Debug for TractModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TractModel")
            .field("path", &self.path)
            .field("network", &self.contract.network)
            .field("inference", &self.inference)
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
        let dir = path.parent().and_then(|d| d.to_str());
        let not_onnx = |e: TractError| load_err(format!("not an ONNX model tract can read: {e:#}"));
        let proto = onnx().proto_model_for_path(path).map_err(not_onnx)?;
        let mut model = parse(&proto, dir).map_err(not_onnx)?;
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
        let whole = model
            .into_optimized()
            .and_then(Runner::new)
            .map_err(|e| load_err(format!("cannot prepare the graph: {e:#}")))?;
        let mut m = TractModel {
            path: path.to_path_buf(),
            contract,
            whole,
            factored: None,
            inference: Inference {
                trunks_shared: false,
                trunks: Vec::new(),
                check_max_abs_diff: None,
                reason: None,
            },
        };
        match factor(&proto, dir, &m.contract) {
            Ok(Some((f, trunks))) => m.adopt(f, trunks),
            Ok(None) => {
                m.inference.reason = Some("no fusion of two inputs in the graph to cut at: each output reads one input or none".into())
            }
            Err(e) => m.inference.reason = Some(format!("the graph cannot be split: {e:#}")),
        }
        Ok(m)
    }

    /// How this model runs masked batches.
    pub fn inference(&self) -> &Inference {
        &self.inference
    }

    /// Runs the whole graph for every mask from now on (for checking the split).
    pub fn without_shared_trunks(mut self) -> TractModel {
        if self.factored.take().is_some() {
            self.inference = Inference {
                trunks_shared: false,
                trunks: Vec::new(),
                check_max_abs_diff: None,
                reason: Some("asked for the whole graph (--whole-graph)".into()),
            };
        }
        self
    }

    /// Uses the split if it gives the whole graph's outputs on a check batch (deterministic
    /// pseudo-random inputs, every single-input mask), within [`CHECK_TOLERANCE`].
    fn adopt(&mut self, f: Factored, trunks: Vec<String>) {
        let n = self.contract.inputs.len();
        let inputs: Vec<Vec<f32>> = (0..n)
            .map(|i| {
                let len = BATCH * self.input_len(i);
                let mut x = 0x9e37_79b9_u32.wrapping_add(i as u32);
                (0..len)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 17;
                        x ^= x << 5;
                        (x >> 8) as f32 / (1u32 << 23) as f32 * 4.0 - 2.0
                    })
                    .collect()
            })
            .collect();
        let mut masks = vec![vec![false; n]];
        masks.extend((0..n).map(|i| (0..n).map(|k| k == i).collect::<Vec<bool>>()));
        let checked = super::whole_per_mask(self, &inputs, &masks)
            .and_then(|whole| Ok((whole, self.run_factored(&f, &inputs, &masks)?)));
        match checked {
            Ok((whole, split)) => {
                let mut worst = 0f32;
                let mut ok = true;
                for (a, b) in whole.iter().flatten().zip(split.iter().flatten()) {
                    let d = (a - b).abs();
                    worst = worst.max(d);
                    ok &= d <= CHECK_TOLERANCE * a.abs().max(1.0);
                }
                if ok {
                    self.factored = Some(f);
                    self.inference = Inference {
                        trunks_shared: true,
                        trunks,
                        check_max_abs_diff: Some(worst),
                        reason: None,
                    };
                } else {
                    self.inference.reason = Some(format!(
                        "the split graph differs from the whole by up to {worst:e} on the check batch"
                    ));
                }
            }
            Err(e) => self.inference.reason = Some(format!("the split graph failed: {e}")),
        }
    }

    fn run_err(&self, e: impl std::fmt::Display) -> ModelError {
        ModelError::Run {
            path: self.path.clone(),
            detail: e.to_string(),
        }
    }

    /// The model's inputs as tensors of one batch.
    fn tensors(&self, inputs: &[Vec<f32>]) -> Result<TVec<TValue>, ModelError> {
        let mut tensors: TVec<TValue> = tvec![];
        for (i, v) in inputs.iter().enumerate() {
            let mut shape = vec![BATCH];
            shape.extend(self.contract.inputs[i].sample_dims().unwrap_or_default());
            let t = Tensor::from_shape(&shape, v).map_err(|e| self.run_err(format!("{e:#}")))?;
            tensors.push(t.into());
        }
        Ok(tensors)
    }

    /// The first output of a run, checked for its size.
    fn first_output(&self, out: &[TValue]) -> Result<Vec<f32>, ModelError> {
        let view = out[0]
            .to_plain_array_view::<f32>()
            .map_err(|e| self.run_err(format!("{e:#}")))?;
        let v: Vec<f32> = view.iter().copied().collect();
        if v.len() != BATCH * self.output_len() {
            return Err(self.run_err(format!(
                "output `{}` has {} values, expected {}",
                self.contract.outputs[0].name,
                v.len(),
                BATCH * self.output_len()
            )));
        }
        Ok(v)
    }

    /// Each trunk once on the batch (if some mask keeps its input), then the head per mask
    /// with a masked input's trunk outputs replaced by the zero input's.
    fn run_factored(
        &self,
        f: &Factored,
        inputs: &[Vec<f32>],
        masks: &[Vec<bool>],
    ) -> Result<Vec<Vec<f32>>, ModelError> {
        let tensors = self.tensors(inputs)?;
        let mut features: Vec<Option<TVec<TValue>>> = Vec::with_capacity(f.trunks.len());
        for t in &f.trunks {
            let used = masks.iter().any(|m| !m[t.input]);
            features.push(if used {
                Some(
                    t.runner
                        .run(tvec![tensors[t.input].clone()])
                        .map_err(|e| self.run_err(format!("{e:#}")))?,
                )
            } else {
                None
            });
        }
        masks
            .iter()
            .map(|m| {
                let mut head_in: TVec<TValue> = tvec![];
                for (t, feat) in f.trunks.iter().zip(&features) {
                    let src = match feat {
                        Some(v) if !m[t.input] => v,
                        _ => &t.zero,
                    };
                    head_in.extend(src.iter().cloned());
                }
                let out = f
                    .head
                    .run(head_in)
                    .map_err(|e| self.run_err(format!("{e:#}")))?;
                self.first_output(&out)
            })
            .collect()
    }
}

/// The graph of `proto`, every input it names resolved.
fn parse(proto: &pb::ModelProto, dir: Option<&str>) -> TractResult<InferenceModel> {
    let r = onnx().parse(proto, dir)?;
    if !r.unresolved_inputs.is_empty() {
        tract_onnx::tract_core::internal::bail!("unresolved inputs: {:?}", r.unresolved_inputs);
    }
    Ok(r.model)
}

/// Cuts the graph at its fusion and prepares each trunk (with its zero-input outputs) and the
/// head for [`BATCH`]; `None` when the graph has nothing to share.
fn factor(
    proto: &pb::ModelProto,
    dir: Option<&str>,
    contract: &Contract,
) -> TractResult<Option<(Factored, Vec<String>)>> {
    let Some(graph) = proto.graph.as_ref() else {
        return Ok(None);
    };
    let Some(cut) = split::find_cut(graph) else {
        return Ok(None);
    };
    // The sub-models keep what selects the operators' semantics (opset, IR version).
    let with_graph = |g: pb::GraphProto| pb::ModelProto {
        graph: Some(g),
        ir_version: proto.ir_version,
        opset_import: proto.opset_import.clone(),
        ..Default::default()
    };
    let mut trunks = Vec::new();
    let mut head_facts = Vec::new();
    let mut names = Vec::new();
    for (input, outputs) in &cut.trunks {
        let spec = &contract.inputs[*input];
        let mut shape = vec![BATCH];
        shape.extend(spec.sample_dims().unwrap_or_default());
        let mut m = parse(&with_graph(split::trunk_graph(graph, *input, outputs)), dir)?;
        m.set_input_fact(0, f32::fact(&shape).into())?;
        let typed = m.into_optimized()?;
        for (k, name) in outputs.iter().enumerate() {
            let fact = typed.output_fact(k)?;
            if fact.datum_type != f32::datum_type() || fact.shape.as_concrete().is_none() {
                tract_onnx::tract_core::internal::bail!(
                    "trunk output `{name}` is {fact:?}, not a float tensor of known shape"
                );
            }
            head_facts.push(fact.clone());
        }
        let runner = Runner::new(typed)?;
        let zero = runner.run(tvec![Tensor::zero::<f32>(&shape)?.into()])?;
        trunks.push(Trunk {
            input: *input,
            runner,
            zero,
        });
        names.push(spec.name.clone());
    }
    let mut head = parse(&with_graph(split::head_graph(graph, &cut)), dir)?;
    for (i, fact) in head_facts.iter().enumerate() {
        let shape: Vec<usize> = fact.shape.as_concrete().unwrap_or_default().to_vec();
        head.set_input_fact(i, f32::fact(&shape).into())?;
    }
    let head = Runner::new(head.into_optimized()?)?;
    Ok(Some((Factored { trunks, head }, names)))
}

impl Model for TractModel {
    fn contract(&self) -> &Contract {
        &self.contract
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn run_batch(&self, inputs: &[Vec<f32>]) -> Result<Vec<f32>, ModelError> {
        let tensors = self.tensors(inputs)?;
        let out = self
            .whole
            .run(tensors)
            .map_err(|e| self.run_err(format!("{e:#}")))?;
        self.first_output(&out)
    }

    fn run_batch_masked(
        &self,
        inputs: &[Vec<f32>],
        masks: &[Vec<bool>],
    ) -> Result<Vec<Vec<f32>>, ModelError> {
        match &self.factored {
            Some(f) if masks.len() > 1 => self.run_factored(f, inputs, masks),
            _ => super::whole_per_mask(self, inputs, masks),
        }
    }
}
