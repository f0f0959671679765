//! Feeding an observation to a graph and reading its outputs back, checked against the card.

use tempo_backends::{Graph, ModelCard, Tensor};
use tempo_core::{Error, Observation, Result, check_finite};

/// The `state` and `task` inputs for `n` identical rows of `obs`.
pub fn state_task(card: &ModelCard, task_index: usize, obs: &Observation, n: usize) -> Result<[Tensor; 2]> {
    if obs.state.len() != card.state_dim {
        return Err(Error::Shape {
            what: format!("observation state for model `{}`", card.name),
            expected: card.state_dim,
            got: obs.state.len(),
            hint: "the environment's state does not match the model card: use the environment the model was trained on",
        });
    }
    check_finite("observation state", &obs.state)?;
    let (s, t) = (card.state_dim, card.instructions.len());
    let mut state = vec![0.0; n * s];
    card.normalization.normalize_state(&obs.state, &mut state[..s]);
    for i in 1..n {
        state.copy_within(..s, i * s);
    }
    let mut task = vec![0.0; n * t];
    for i in 0..n {
        task[i * t + task_index] = 1.0;
    }
    Ok([Tensor { shape: vec![n, s], data: state }, Tensor { shape: vec![n, t], data: task }])
}

/// Runs `graph` and returns its outputs after checking their count, shapes and values.
pub fn run(
    graph: &mut dyn Graph,
    card: &ModelCard,
    inputs: &[Tensor],
    names: &[String],
    shapes: &[Vec<usize>],
) -> Result<Vec<Tensor>> {
    let outputs = graph.run(inputs)?;
    if outputs.len() != names.len() {
        return Err(Error::Shape {
            what: format!("outputs of model `{}` on {}", card.name, graph.runtime()),
            expected: names.len(),
            got: outputs.len(),
            hint: "the exported graph does not match its model card: re-export the model",
        });
    }
    for ((out, name), shape) in outputs.iter().zip(names).zip(shapes) {
        out.expect_shape(name, shape)?;
        check_finite(&format!("output `{name}` of model `{}` on {}", card.name, graph.runtime()), &out.data)?;
    }
    Ok(outputs)
}
