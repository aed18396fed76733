//! The optimiser of every native training.

/// Adam (Kingma & Ba) with PyTorch's defaults: β = (0.9, 0.999), ε = 1e-8.
#[derive(Clone, Debug)]
pub struct Adam {
    learning_rate: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    steps: i32,
}

/// What Adam carries from one step to the next: the moment estimates and the step count. With the
/// parameters, it is all a training needs to go on in another process exactly as it would have here.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamState {
    /// First-moment estimates, one per parameter.
    pub m: Vec<f32>,
    /// Second-moment estimates, one per parameter.
    pub v: Vec<f32>,
    /// Steps taken.
    pub steps: i32,
}

impl Adam {
    /// Its state.
    pub fn state(&self) -> AdamState {
        AdamState { m: self.m.clone(), v: self.v.clone(), steps: self.steps }
    }

    /// Goes on from `state`, refused when it is not for as many parameters as this optimiser's.
    pub fn restore(&mut self, state: AdamState) -> Result<(), String> {
        if state.m.len() != self.m.len() || state.v.len() != self.v.len() || state.steps < 0 {
            return Err(format!("an optimiser state of {} and {} moments after {} steps, for {} parameters", state.m.len(), state.v.len(), state.steps, self.m.len()));
        }
        (self.m, self.v, self.steps) = (state.m, state.v, state.steps);
        Ok(())
    }

    /// An optimiser for `n` parameters.
    pub fn new(n: usize, learning_rate: f32) -> Adam {
        Adam { learning_rate, m: vec![0.0; n], v: vec![0.0; n], steps: 0 }
    }

    /// One descent step: `params ← params − lr · m̂ / (√v̂ + ε)`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        self.steps += 1;
        let c1 = 1.0 - B1.powi(self.steps);
        let c2 = 1.0 - B2.powi(self.steps);
        let lr = self.learning_rate;
        for ((p, g), (m, v)) in params.iter_mut().zip(grad).zip(self.m.iter_mut().zip(self.v.iter_mut())) {
            *m = B1 * *m + (1.0 - B1) * g;
            *v = B2 * *v + (1.0 - B2) * g * g;
            *p -= lr * (*m / c1) / ((*v / c2).sqrt() + 1e-8);
        }
    }
}
