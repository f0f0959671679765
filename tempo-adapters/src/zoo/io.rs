//! Feeding an observation to a graph and reading its outputs back, checked against the card.

use tempo_backends::{Graph, ModelCard, Tensor};
use tempo_core::{Error, Image, Observation, Result, check_finite};

/// The observation inputs of `card` for `n` identical rows of `obs`: `state`, `task` and, for a
/// model that reads images, `image` (`[n, 3, side, side]`, each byte / 255).
pub fn observation_inputs(
    card: &ModelCard,
    task_index: usize,
    obs: &Observation,
    n: usize,
) -> Result<Vec<Tensor>> {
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
    let mut inputs =
        vec![Tensor { shape: vec![n, s], data: state }, Tensor { shape: vec![n, t], data: task }];
    if let Some(side) = card.image_side() {
        inputs.push(image_input(card, side, obs.image.as_ref(), n)?);
    }
    Ok(inputs)
}

/// `image` as the graph reads it: channel-major `[n, 3, side, side]` floats, each byte / 255.
fn image_input(card: &ModelCard, side: usize, image: Option<&Image>, n: usize) -> Result<Tensor> {
    let image = image.ok_or_else(|| {
        Error::config(
            "observation",
            format!(
                "has no image, but model `{}` reads a {side}x{side} RGB image: render one (TempoBench: build with --features renderer; `tempo eval` then renders for such a model)",
                card.name
            ),
        )
    })?;
    if image.width != side
        || image.height != side
        || image.channels != 3
        || image.data.len() != side * side * 3
    {
        return Err(Error::Shape {
            what: format!(
                "observation image of {}x{}x{} for model `{}` (want {side}x{side}x3)",
                image.width, image.height, image.channels, card.name
            ),
            expected: side * side * 3,
            got: image.data.len(),
            hint: "render the camera at the size the model was trained on",
        });
    }
    let plane = side * side;
    let mut data = vec![0.0; n * 3 * plane];
    for (p, rgb) in image.data.chunks_exact(3).enumerate() {
        for (c, &v) in rgb.iter().enumerate() {
            data[c * plane + p] = f32::from(v) / 255.0;
        }
    }
    let one = 3 * plane;
    for i in 1..n {
        data.copy_within(..one, i * one);
    }
    Ok(Tensor { shape: vec![n, 3, side, side], data })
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
