//! A trained network as a [`SensingPolicy`].

use shared::{Observation, ViewAction};

use super::{InputTable, Lstm, ACTIONS, START_TOKEN};
use crate::policy::SensingPolicy;

/// Per-episode memory: `h`, `c` and the current action probabilities.
#[derive(Clone, Debug)]
pub struct FrozenLstm {
    lstm: Lstm,
    table: InputTable,
}

impl FrozenLstm {
    /// Precomputes the input table (`vocabulary × 4·hidden` floats).
    pub fn new(lstm: Lstm) -> FrozenLstm {
        let table = InputTable::complete(&lstm);
        FrozenLstm { lstm, table }
    }

    /// The network.
    pub fn lstm(&self) -> &Lstm {
        &self.lstm
    }

    /// Its complete input table.
    pub fn table(&self) -> &InputTable {
        &self.table
    }

    fn advance(&self, memory: &mut [f32], token: u32) {
        let hd = self.lstm.shape.hidden;
        let row = [self.table.lookup(token).expect("a complete table holds every token")];
        let (state, probs) = memory.split_at_mut(2 * hd);
        let prev = state.to_vec();
        let (h, c) = state.split_at_mut(hd);
        let mut gates = vec![0.0; 4 * hd];
        let mut tanh_c = vec![0.0; hd];
        self.lstm.step(&self.table, &row, &prev[..hd], &prev[hd..], h, c, &mut gates, &mut tanh_c, probs);
    }
}

impl SensingPolicy for FrozenLstm {
    fn describe(&self) -> String {
        format!("lstm(hidden {})", self.lstm.shape.hidden)
    }
    fn memory_len(&self) -> usize {
        2 * self.lstm.shape.hidden + ACTIONS
    }
    fn reset(&self, memory: &mut [f32]) {
        memory.fill(0.0);
        self.advance(memory, START_TOKEN);
    }
    fn action_probabilities(&self, memory: &[f32]) -> [f64; ACTIONS] {
        let p = &memory[2 * self.lstm.shape.hidden..];
        std::array::from_fn(|a| p[a] as f64)
    }
    fn observe(&self, memory: &mut [f32], action: ViewAction, observation: Observation) {
        self.advance(memory, self.lstm.shape.tokens.token(action, observation));
    }
}
