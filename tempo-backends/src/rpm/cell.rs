//! The RPM's layers: the two-layer MLP and the GRU / LSTM cell with PyTorch's equations.
//!
//! The recurrent cell is written here rather than taken from `burn::nn`: the gates are fused (one
//! matmul per input and step instead of three), and its parameters map one to one onto
//! `torch.nn.GRU` / `GRUCell` / `LSTMCell` (the fused weights `[in, G * d]` with the gate column
//! blocks in PyTorch's order, r, z, n for a GRU and i, f, g, o for an LSTM).

use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, tanh};
use burn::tensor::module::linear;

/// `fc2(ReLU(fc1(x)))`.
#[derive(Module, Debug)]
pub struct Mlp {
    /// First layer.
    pub fc1: Linear,
    /// Second layer.
    pub fc2: Linear,
}

impl Mlp {
    /// `fc2(ReLU(fc1(x)))`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(relu(self.fc1.forward(x)))
    }
}

/// A GRU or LSTM cell with PyTorch's equations and fused gate weights.
#[derive(Module, Debug)]
pub struct RnnCell {
    /// `[in, G * d]`: PyTorch's `weight_ih` transposed.
    pub weight_ih: Param<Tensor<2>>,
    /// `[d, G * d]`: PyTorch's `weight_hh` transposed.
    pub weight_hh: Param<Tensor<2>>,
    /// `[G * d]`.
    pub bias_ih: Param<Tensor<1>>,
    /// `[G * d]`.
    pub bias_hh: Param<Tensor<1>>,
    /// Hidden width `d`.
    pub hidden: usize,
    /// LSTM (gates i, f, g, o) rather than GRU (gates r, z, n).
    pub lstm: bool,
}

/// The state of a recurrent cell: `h`, plus `c` for an LSTM.
#[derive(Debug, Clone)]
pub struct CellState {
    /// Hidden state `[B, d]`.
    pub h: Tensor<2>,
    /// LSTM cell state `[B, d]`.
    pub c: Option<Tensor<2>>,
}

impl CellState {
    /// Rows `start..start + len`.
    pub(crate) fn rows(&self, start: usize, len: usize) -> CellState {
        CellState {
            h: self.h.clone().narrow(0, start, len),
            c: self.c.clone().map(|c| c.narrow(0, start, len)),
        }
    }

    /// Rows of several states, stacked.
    pub(crate) fn cat(states: Vec<CellState>) -> CellState {
        let lstm = states[0].c.is_some();
        let (hs, cs): (Vec<_>, Vec<_>) = states.into_iter().map(|s| (s.h, s.c)).unzip();
        CellState {
            h: Tensor::cat(hs, 0),
            c: lstm.then(|| Tensor::cat(cs.into_iter().flatten().collect(), 0)),
        }
    }

    /// `[B, S]`: `h` for a GRU, `concat(h, c)` for an LSTM (`docs/MONITOR.md`).
    pub fn flat(self) -> Tensor<2> {
        match self.c {
            None => self.h,
            Some(c) => Tensor::cat(vec![self.h, c], 1),
        }
    }
}

impl RnnCell {
    /// A cell from PyTorch's fused tensors: `weight_ih [G * d, in]`, `weight_hh [G * d, d]`,
    /// `bias_ih`, `bias_hh [G * d]`, rows in gate order (r, z, n or i, f, g, o).
    pub fn from_torch(
        weight_ih: &crate::Tensor,
        weight_hh: &crate::Tensor,
        bias_ih: &crate::Tensor,
        bias_hh: &crate::Tensor,
        lstm: bool,
        device: &Device,
    ) -> RnnCell {
        let gates = if lstm { 4 } else { 3 };
        let w = |t: &crate::Tensor| {
            let (rows, cols) = (t.shape[0], t.shape[1]);
            Param::from_data(TensorData::new(transposed(&t.data, rows, cols), [cols, rows]), device)
        };
        let b = |t: &crate::Tensor| Param::from_data(TensorData::new(t.data.clone(), [t.data.len()]), device);
        RnnCell {
            weight_ih: w(weight_ih),
            weight_hh: w(weight_hh),
            bias_ih: b(bias_ih),
            bias_hh: b(bias_hh),
            hidden: weight_hh.shape[0] / gates,
            lstm,
        }
    }

    /// Zero state for `rows` rows.
    pub fn zeros(&self, rows: usize, device: &Device) -> CellState {
        let z = || Tensor::zeros([rows, self.hidden], device);
        CellState { h: z(), c: self.lstm.then(z) }
    }

    /// A state from its flat `[B, S]` form.
    pub fn unflat(&self, state: Tensor<2>) -> CellState {
        let d = self.hidden;
        if self.lstm {
            CellState { h: state.clone().narrow(1, 0, d), c: Some(state.narrow(1, d, d)) }
        } else {
            CellState { h: state, c: None }
        }
    }

    /// One step: `x [B, in]`, `state` -> the next state.
    pub fn step(&self, x: Tensor<2>, state: CellState) -> CellState {
        let d = self.hidden;
        let gi = linear(x, self.weight_ih.val(), Some(self.bias_ih.val()));
        let gh = linear(state.h.clone(), self.weight_hh.val(), Some(self.bias_hh.val()));
        match state.c {
            None => {
                // torch.nn.GRUCell: r = s(W_ir x + b_ir + W_hr h + b_hr), z likewise,
                // n = tanh(W_in x + b_in + r * (W_hn h + b_hn)), h' = (1 - z) * n + z * h.
                let rz = sigmoid(gi.clone().narrow(1, 0, 2 * d) + gh.clone().narrow(1, 0, 2 * d));
                let r = rz.clone().narrow(1, 0, d);
                let z = rz.narrow(1, d, d);
                let n = tanh(gi.narrow(1, 2 * d, d) + r * gh.narrow(1, 2 * d, d));
                let h = z.clone().neg().add_scalar(1.0) * n + z * state.h;
                CellState { h, c: None }
            }
            Some(c) => {
                // torch.nn.LSTMCell: gates i, f, g, o; c' = f * c + i * g, h' = o * tanh(c').
                let g = gi + gh;
                let i = sigmoid(g.clone().narrow(1, 0, d));
                let f = sigmoid(g.clone().narrow(1, d, d));
                let gg = tanh(g.clone().narrow(1, 2 * d, d));
                let o = sigmoid(g.narrow(1, 3 * d, d));
                let c = f * c + i * gg;
                CellState { h: o * tanh(c.clone()), c: Some(c) }
            }
        }
    }
}

/// Row-major `[rows, cols]` -> `[cols, rows]`.
pub(crate) fn transposed(data: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; data.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = data[r * cols + c];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rpm::data::tests::{dev, host};

    fn t1(data: Vec<f32>) -> crate::Tensor {
        crate::Tensor { shape: vec![data.len()], data }
    }

    fn t2(rows: usize, cols: usize, data: Vec<f32>) -> crate::Tensor {
        crate::Tensor::new(vec![rows, cols], data).unwrap()
    }

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    #[test]
    fn gru_cell_follows_pytorch_gate_order_r_z_n() {
        // d = 1, in = 1: weight_ih rows [r, z, n] = [0.5, -0.3, 0.8], weight_hh [0.2, 0.4, -0.6],
        // bias_ih [0.1, 0.2, 0.3], bias_hh [-0.1, 0.05, 0.2]; x = 0.7, h = -0.4.
        let cell = RnnCell::from_torch(
            &t2(3, 1, vec![0.5, -0.3, 0.8]),
            &t2(3, 1, vec![0.2, 0.4, -0.6]),
            &t1(vec![0.1, 0.2, 0.3]),
            &t1(vec![-0.1, 0.05, 0.2]),
            false,
            &dev(),
        );
        let (x, h) = (0.7f64, -0.4f64);
        let r = sig(0.5 * x + 0.1 + 0.2 * h - 0.1);
        let z = sig(-0.3 * x + 0.2 + 0.4 * h + 0.05);
        let n = (0.8 * x + 0.3 + r * (-0.6 * h + 0.2)).tanh();
        let want = (1.0 - z) * n + z * h;
        let xs = Tensor::<2>::from_data([[0.7f32]], &dev());
        let state = CellState { h: Tensor::from_data([[-0.4f32]], &dev()), c: None };
        let got = host(cell.step(xs, state).h)[0] as f64;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }

    #[test]
    fn lstm_cell_follows_pytorch_gate_order_i_f_g_o() {
        let cell = RnnCell::from_torch(
            &t2(4, 1, vec![0.5, -0.3, 0.8, 0.1]),
            &t2(4, 1, vec![0.2, 0.4, -0.6, 0.3]),
            &t1(vec![0.1, 0.2, 0.3, -0.2]),
            &t1(vec![-0.1, 0.05, 0.2, 0.1]),
            true,
            &dev(),
        );
        let (x, h, c) = (0.7f64, -0.4f64, 0.9f64);
        let i = sig(0.5 * x + 0.1 + 0.2 * h - 0.1);
        let f = sig(-0.3 * x + 0.2 + 0.4 * h + 0.05);
        let g = (0.8 * x + 0.3 - 0.6 * h + 0.2).tanh();
        let o = sig(0.1 * x - 0.2 + 0.3 * h + 0.1);
        let c2 = f * c + i * g;
        let h2 = o * c2.tanh();
        let state = cell.unflat(Tensor::from_data([[-0.4f32, 0.9]], &dev()));
        let next = cell.step(Tensor::from_data([[0.7f32]], &dev()), state).flat();
        let got = host(next);
        assert!(
            (got[0] as f64 - h2).abs() < 1e-6 && (got[1] as f64 - c2).abs() < 1e-6,
            "{got:?} vs {h2} {c2}"
        );
    }
}
