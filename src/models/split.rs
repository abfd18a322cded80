//! Where a multi-sensor graph's sensors meet: the ONNX graph cut into one trunk per input
//! (every node that depends on that input alone) and a head (the fusion and what follows).
//!
//! evaluate-steering scores every sample three times, with both sensors, with the camera
//! zeroed and with the LiDAR zeroed. The convolutional trunks are almost all of a
//! network's work, and in those three runs each trunk sees only two different inputs: the
//! sample's own, or zeros. Cut at the fusion, a sample costs one pass of each trunk (the
//! zero input's features are computed once per model) and three passes of the small head,
//! not three passes of the whole graph. The cut is found from the graph alone, so it
//! applies to any network with per-sensor branches, not only the shipped ones.

use std::collections::{HashMap, HashSet};

use tract_onnx::pb::{self, GraphProto, NodeProto, ValueInfoProto};

/// Where the graph fuses its inputs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cut {
    /// Per trunk: the graph input it reads (index into the non-initializer inputs) and the
    /// tensors it alone produces that the fusion reads, in the order the graph first uses them.
    pub trunks: Vec<(usize, Vec<String>)>,
}

impl Cut {
    /// Every cut tensor, trunk by trunk: the head's inputs in order.
    pub fn head_inputs(&self) -> Vec<String> {
        self.trunks
            .iter()
            .flat_map(|(_, t)| t.iter().cloned())
            .collect()
    }
}

/// The graph's inputs that are not initializers (older exporters list both).
pub fn real_inputs(g: &GraphProto) -> Vec<&ValueInfoProto> {
    let inits: HashSet<&str> = g.initializer.iter().map(|t| t.name.as_str()).collect();
    g.input
        .iter()
        .filter(|i| !inits.contains(i.name.as_str()))
        .collect()
}

/// Finds the cut of a graph with at least two inputs whose first output depends on two or
/// more of them; `None` when there is nothing to share (one input, an output fed by one
/// sensor alone, or control flow with subgraphs, whose dependencies are not followed).
pub fn find_cut(g: &GraphProto) -> Option<Cut> {
    let inputs = real_inputs(g);
    if inputs.len() < 2 || inputs.len() > 64 || g.output.is_empty() {
        return None;
    }
    // The set of graph inputs each tensor depends on, as a bit mask; nodes are in
    // topological order (an ONNX requirement), and initializers and constants depend on none.
    let mut deps: HashMap<&str, u64> = HashMap::new();
    for (i, v) in inputs.iter().enumerate() {
        deps.insert(v.name.as_str(), 1 << i);
    }
    let mut cuts: Vec<(u64, &str)> = Vec::new();
    for node in &g.node {
        if node
            .attribute
            .iter()
            .any(|a| a.g.is_some() || !a.graphs.is_empty())
        {
            return None;
        }
        let mask = node
            .input
            .iter()
            .fold(0, |m, t| m | deps.get(t.as_str()).copied().unwrap_or(0));
        if mask.count_ones() >= 2 {
            for t in &node.input {
                let d = deps.get(t.as_str()).copied().unwrap_or(0);
                if d.count_ones() == 1 && !cuts.iter().any(|(_, c)| c == t) {
                    cuts.push((d, t.as_str()));
                }
            }
        }
        for o in &node.output {
            deps.insert(o.as_str(), mask);
        }
    }
    let out = deps.get(g.output[0].name.as_str()).copied().unwrap_or(0);
    if out.count_ones() < 2 {
        return None;
    }
    let trunks: Vec<(usize, Vec<String>)> = (0..inputs.len())
        .filter_map(|i| {
            let t: Vec<String> = cuts
                .iter()
                .filter(|(d, _)| *d == 1 << i)
                .map(|(_, c)| c.to_string())
                .collect();
            (!t.is_empty()).then_some((i, t))
        })
        .collect();
    (trunks.len() >= 2).then_some(Cut { trunks })
}

/// The nodes needed to compute `outputs`, not looking past `stop` (tensors given as
/// inputs), in the graph's order; and the initializers they read.
fn closure(g: &GraphProto, outputs: &[String], stop: &HashSet<&str>) -> GraphProto {
    let producer: HashMap<&str, usize> = g
        .node
        .iter()
        .enumerate()
        .flat_map(|(k, n)| n.output.iter().map(move |o| (o.as_str(), k)))
        .collect();
    let mut keep = vec![false; g.node.len()];
    let mut todo: Vec<&str> = outputs.iter().map(|s| s.as_str()).collect();
    let mut seen: HashSet<&str> = HashSet::new();
    while let Some(t) = todo.pop() {
        if stop.contains(t) || !seen.insert(t) {
            continue;
        }
        if let Some(&k) = producer.get(t) {
            if !keep[k] {
                keep[k] = true;
                todo.extend(g.node[k].input.iter().map(|s| s.as_str()));
            }
        }
    }
    let node: Vec<NodeProto> = g
        .node
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(n, _)| n.clone())
        .collect();
    let used: HashSet<&str> = node
        .iter()
        .flat_map(|n| n.input.iter().map(|s| s.as_str()))
        .chain(outputs.iter().map(|s| s.as_str()))
        .collect();
    GraphProto {
        initializer: g
            .initializer
            .iter()
            .filter(|t| used.contains(t.name.as_str()))
            .cloned()
            .collect(),
        node,
        name: g.name.clone(),
        output: outputs.iter().map(|o| named(o)).collect(),
        ..Default::default()
    }
}

/// A value with a name and no type (outputs; tract infers them).
fn named(name: &str) -> ValueInfoProto {
    ValueInfoProto {
        name: name.to_string(),
        ..Default::default()
    }
}

/// A float tensor input of unknown shape (the caller sets the shape).
fn float_input(name: &str) -> ValueInfoProto {
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: None,
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// The trunk of graph input `input`: that input alone, producing `outputs`.
pub fn trunk_graph(g: &GraphProto, input: usize, outputs: &[String]) -> GraphProto {
    let mut sub = closure(g, outputs, &HashSet::new());
    sub.input = vec![real_inputs(g)[input].clone()];
    sub
}

/// The head: the cut tensors in, the graph's first output out.
pub fn head_graph(g: &GraphProto, cut: &Cut) -> GraphProto {
    let inputs = cut.head_inputs();
    let stop: HashSet<&str> = inputs.iter().map(|s| s.as_str()).collect();
    let mut sub = closure(g, &[g.output[0].name.clone()], &stop);
    sub.input = inputs.iter().map(|t| float_input(t)).collect();
    sub
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(op: &str, inputs: &[&str], outputs: &[&str]) -> NodeProto {
        NodeProto {
            op_type: op.into(),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outputs.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        }
    }

    fn init(name: &str) -> pb::TensorProto {
        pb::TensorProto {
            name: name.into(),
            ..Default::default()
        }
    }

    /// a → conv → relu ─┐
    ///                  concat → matmul → y,  with the gate reading the camera branch too.
    /// b → conv → flat ─┘
    fn two_branch() -> GraphProto {
        GraphProto {
            input: vec![named("a"), named("b"), named("wa")],
            output: vec![named("y")],
            initializer: vec![init("wa"), init("wb"), init("wh"), init("unused")],
            node: vec![
                node("Conv", &["a", "wa"], &["ca"]),
                node("Relu", &["ca"], &["ea"]),
                node("Conv", &["b", "wb"], &["cb"]),
                node("Flatten", &["cb"], &["eb"]),
                node("Constant", &[], &["k"]),
                node("Concat", &["ea", "eb"], &["cat"]),
                node("MatMul", &["cat", "wh"], &["m"]),
                node("Mul", &["m", "ea"], &["g"]),
                node("Add", &["g", "k"], &["y"]),
            ],
            ..Default::default()
        }
    }

    #[test]
    fn the_cut_is_where_each_input_alone_meets_the_other() {
        let g = two_branch();
        let cut = find_cut(&g).expect("a cut");
        assert_eq!(
            cut.trunks,
            vec![(0, vec!["ea".to_string()]), (1, vec!["eb".to_string()])]
        );
        assert_eq!(cut.head_inputs(), vec!["ea", "eb"]);
    }

    #[test]
    fn trunks_and_head_hold_only_their_nodes_and_weights() {
        let g = two_branch();
        let cut = find_cut(&g).unwrap();
        let ops = |s: &GraphProto| {
            s.node
                .iter()
                .map(|n| n.output[0].clone())
                .collect::<Vec<_>>()
        };
        let inits = |s: &GraphProto| {
            s.initializer
                .iter()
                .map(|t| t.name.clone())
                .collect::<Vec<_>>()
        };
        let ta = trunk_graph(&g, 0, &cut.trunks[0].1);
        assert_eq!(ops(&ta), ["ca", "ea"]);
        assert_eq!(inits(&ta), ["wa"]);
        assert_eq!(ta.input[0].name, "a");
        assert_eq!(ta.output[0].name, "ea");
        let tb = trunk_graph(&g, 1, &cut.trunks[1].1);
        assert_eq!(ops(&tb), ["cb", "eb"]);
        let h = head_graph(&g, &cut);
        assert_eq!(ops(&h), ["k", "cat", "m", "g", "y"]);
        assert_eq!(inits(&h), ["wh"]);
        let names: Vec<_> = h.input.iter().map(|i| i.name.as_str()).collect();
        assert_eq!(names, ["ea", "eb"]);
    }

    #[test]
    fn nothing_to_share_gives_no_cut() {
        let mut one_sided = two_branch();
        // y no longer reads the LiDAR branch.
        one_sided
            .node
            .retain(|n| !["cat", "m", "g", "y"].contains(&n.output[0].as_str()));
        one_sided.node.push(node("Add", &["ea", "k"], &["y"]));
        assert_eq!(find_cut(&one_sided), None);

        let mut single = two_branch();
        single.input.truncate(1);
        assert_eq!(find_cut(&single), None);

        let mut looped = two_branch();
        looped.node[1].attribute.push(pb::AttributeProto {
            g: Some(GraphProto::default()),
            ..Default::default()
        });
        assert_eq!(find_cut(&looped), None);
    }

    #[test]
    fn initializers_listed_as_inputs_are_not_sensors() {
        let g = two_branch();
        let names: Vec<_> = real_inputs(&g).iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["a", "b"]);
    }

    /// A random graph: node k reads one or two of {a, b, w, earlier outputs}; y is the last.
    fn random_graph(picks: &[(u8, u8, bool)]) -> GraphProto {
        let mut names: Vec<String> = vec!["a".into(), "b".into(), "w".into()];
        let mut nodes = Vec::new();
        for (k, &(p, q, two)) in picks.iter().enumerate() {
            let out = if k + 1 == picks.len() {
                "y".to_string()
            } else {
                format!("t{k}")
            };
            let mut ins = vec![names[p as usize % names.len()].clone()];
            if two {
                ins.push(names[q as usize % names.len()].clone());
            }
            let ins: Vec<&str> = ins.iter().map(|s| s.as_str()).collect();
            nodes.push(node("Op", &ins, &[&out]));
            names.push(out);
        }
        GraphProto {
            input: vec![named("a"), named("b")],
            output: vec![named("y")],
            initializer: vec![init("w")],
            node: nodes,
            ..Default::default()
        }
    }

    /// The inputs each tensor depends on, computed directly (bit 0 = a, bit 1 = b).
    fn deps_of(g: &GraphProto) -> HashMap<String, u8> {
        let mut d: HashMap<String, u8> = [("a".to_string(), 1), ("b".to_string(), 2)].into();
        for n in &g.node {
            let m = n
                .input
                .iter()
                .fold(0, |m, t| m | d.get(t).copied().unwrap_or(0));
            d.insert(n.output[0].clone(), m);
        }
        d
    }

    proptest::proptest! {
        /// Whatever the graph, a cut's trunks hold only nodes of their own input (or
        /// constants), the head only fusion (or constant) nodes, every tensor a part reads is made in it or given
        /// to it, and together they hold every node the output needs.
        #[test]
        fn a_cut_partitions_the_graph(picks in proptest::collection::vec((0u8..40, 0u8..40, proptest::bool::ANY), 1..30)) {
            let g = random_graph(&picks);
            let deps = deps_of(&g);
            let Some(cut) = find_cut(&g) else {
                // No cut only when the output does not read both inputs.
                proptest::prop_assert!(deps["y"] != 3, "no cut of a fused graph");
                return Ok(());
            };
            proptest::prop_assert_eq!(deps["y"], 3);
            let mut covered: HashSet<String> = HashSet::new();
            let check = |sub: &GraphProto, given: &[String], want: &dyn Fn(u8) -> bool| {
                let mut have: HashSet<&str> = given.iter().map(|s| s.as_str()).collect();
                have.insert("w");
                for n in &sub.node {
                    assert!(want(deps[&n.output[0]]), "node {} deps {}", n.output[0], deps[&n.output[0]]);
                    for t in &n.input {
                        assert!(have.contains(t.as_str()), "{t} read before it is made");
                    }
                    have.insert(&n.output[0]);
                }
                for o in &sub.output {
                    assert!(have.contains(o.name.as_str()), "output {} not made", o.name);
                }
            };
            for (i, outs) in &cut.trunks {
                let t = trunk_graph(&g, *i, outs);
                let input = [if *i == 0 { "a" } else { "b" }.to_string()];
                let bit = 1u8 << i;
                // Constant nodes (reading weights alone) go with whichever part reads them.
                check(&t, &input, &|d| d == bit || d == 0);
                covered.extend(t.node.iter().map(|n| n.output[0].clone()));
            }
            let h = head_graph(&g, &cut);
            check(&h, &cut.head_inputs(), &|d| d != 1 && d != 2);
            covered.extend(h.node.iter().map(|n| n.output[0].clone()));
            // Every node on a path to y is in some part.
            let whole = closure(&g, &["y".to_string()], &HashSet::new());
            for n in &whole.node {
                proptest::prop_assert!(covered.contains(&n.output[0]), "{} in no part", n.output[0]);
            }
        }
    }
}
