//! The contract a trained model carries in its ONNX metadata (`ugvdata.contract`, schema
//! `schemas/model-contract.schema.json`): what each input holds and how it is normalised,
//! what the outputs mean, the class names.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The contract's schema identifier.
pub const CONTRACT_SCHEMA: &str = "ugvdata/model-contract/1";

/// The metadata key the contract is stored under.
pub const CONTRACT_KEY: &str = "ugvdata.contract";

/// What a model is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Steering from the camera image and the range image.
    Steering,
    /// Scene class from a camera image.
    Scene,
}

/// One input or output tensor.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TensorSpec {
    /// Tensor name in the graph.
    pub name: String,
    /// Shape; the first axis is the batch (`"N"`), the others are numbers.
    pub shape: Vec<serde_json::Value>,
    /// Element type (`float32`).
    pub dtype: String,
}

impl TensorSpec {
    /// The per-sample dimensions (the shape without the batch axis).
    pub fn sample_dims(&self) -> Option<Vec<usize>> {
        self.shape
            .iter()
            .skip(1)
            .map(|v| v.as_u64().map(|d| d as usize))
            .collect()
    }
}

/// Mean and standard deviation of one input channel.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Moments {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (> 0).
    pub std: f64,
}

/// The parsed contract.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Contract {
    /// [`CONTRACT_SCHEMA`].
    pub schema: String,
    /// What the model is for.
    pub task: Task,
    /// Network name (`NetGated`, `SceneNet`, ...).
    pub network: String,
    /// Inputs, in the graph's order.
    pub inputs: Vec<TensorSpec>,
    /// Outputs, in the graph's order.
    pub outputs: Vec<TensorSpec>,
    /// Channel moments inputs are normalised with (`rgb_r`, `rgb_g`, `rgb_b`, `range`).
    pub normalisation: BTreeMap<String, Moments>,
    /// Steering: output × this = command in [-100, 100].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_scale: Option<f64>,
    /// Scene: class names in output order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub classes: Option<Vec<String>>,
    /// Steering: the training split's mean command (the mean predictor's constant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_steering: Option<f64>,
    /// How the training frames were decoded from JPEG (the dataset's camera.jpeg_scaling):
    /// classifying a drive's frames decodes them the same way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jpeg_scaling: Option<crate::config::dataset::JpegScaling>,
}

impl Contract {
    /// Parses and checks the contract's own consistency (not yet against the graph).
    pub fn parse(text: &str) -> Result<Contract, String> {
        let c: Contract =
            serde_json::from_str(text).map_err(|e| format!("contract is not valid: {e}"))?;
        if c.schema != CONTRACT_SCHEMA {
            return Err(format!(
                "contract schema is `{}`, expected `{CONTRACT_SCHEMA}`",
                c.schema
            ));
        }
        let need: &[&str] = match c.task {
            Task::Steering => &["rgb_r", "rgb_g", "rgb_b", "range"],
            Task::Scene => &["rgb_r", "rgb_g", "rgb_b"],
        };
        for n in need {
            match c.normalisation.get(*n) {
                Some(m) if m.std > 0.0 && m.mean.is_finite() && m.std.is_finite() => {}
                Some(_) => {
                    return Err(format!(
                        "normalisation `{n}` needs a finite mean and std > 0"
                    ))
                }
                None => return Err(format!("normalisation has no `{n}`")),
            }
        }
        for t in c.inputs.iter().chain(&c.outputs) {
            if t.dtype != "float32" {
                return Err(format!(
                    "tensor `{}` is {}, expected float32",
                    t.name, t.dtype
                ));
            }
            if t.sample_dims().is_none() {
                return Err(format!(
                    "tensor `{}` has a shape that is not N × numbers",
                    t.name
                ));
            }
        }
        match c.task {
            Task::Steering => {
                let names: Vec<&str> = c.inputs.iter().map(|t| t.name.as_str()).collect();
                if names != ["rgb", "range"] || c.outputs.len() != 1 {
                    return Err(format!(
                        "a steering model takes inputs rgb, range and has one output; this one takes {}",
                        names.join(", ")
                    ));
                }
                if !c.output_scale.is_some_and(|s| s > 0.0) {
                    return Err("a steering model needs output_scale > 0".into());
                }
            }
            Task::Scene => {
                let classes = c.classes.as_ref().filter(|c| !c.is_empty());
                let Some(classes) = classes else {
                    return Err("a scene model needs its class names (`classes`)".into());
                };
                let out = c.outputs.first().and_then(TensorSpec::sample_dims);
                if c.inputs.len() != 1 || out != Some(vec![classes.len()]) {
                    return Err(format!(
                        "a scene model takes one image and gives one probability per class ({})",
                        classes.len()
                    ));
                }
            }
        }
        Ok(c)
    }

    /// The moments of channel `name` (checked present by [`Contract::parse`]).
    pub fn moments(&self, name: &str) -> Moments {
        self.normalisation[name]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steering() -> serde_json::Value {
        serde_json::json!({
            "schema": CONTRACT_SCHEMA, "task": "steering", "network": "NetGated",
            "inputs": [{"name": "rgb", "shape": ["N", 3, 120, 160], "dtype": "float32"},
                       {"name": "range", "shape": ["N", 1, 16, 900], "dtype": "float32"}],
            "outputs": [{"name": "steering", "shape": ["N", 1], "dtype": "float32"}],
            "normalisation": {"rgb_r": {"mean": 1.0, "std": 2.0}, "rgb_g": {"mean": 1.0, "std": 2.0},
                              "rgb_b": {"mean": 1.0, "std": 2.0}, "range": {"mean": 3.0, "std": 1.0}},
            "output_scale": 100.0
        })
    }

    #[test]
    fn a_steering_contract_parses() {
        let c = Contract::parse(&steering().to_string()).unwrap();
        assert_eq!(c.task, Task::Steering);
        assert_eq!(c.inputs[1].sample_dims(), Some(vec![1, 16, 900]));
        assert_eq!(c.moments("range").mean, 3.0);
    }

    #[test]
    fn bad_contracts_say_what_is_wrong() {
        let mut v = steering();
        v["normalisation"]["range"]["std"] = 0.0.into();
        assert!(Contract::parse(&v.to_string())
            .unwrap_err()
            .contains("range"));
        let mut v = steering();
        v["inputs"][0]["name"] = "image".into();
        assert!(Contract::parse(&v.to_string())
            .unwrap_err()
            .contains("rgb, range"));
        let mut v = steering();
        v["schema"] = "other/1".into();
        assert!(Contract::parse(&v.to_string())
            .unwrap_err()
            .contains("schema"));
        assert!(Contract::parse("{").unwrap_err().contains("not valid"));
    }
}
