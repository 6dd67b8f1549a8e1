//! Generalised advantage estimation GAE(λ) with termination masks and fragment-end bootstrap.

use quadgain_protocol::mlp::Float;

/// Advantages and returns of one environment's rollout fragment of `n` steps (SB3 semantics).
///
/// With `d_t = dones[t]` (step `t` ended its episode, so the next stored observation starts a
/// new one) and `V(s_n) = bootstrap_value` (the value of the observation after the fragment):
///
/// ```text
/// δ_t = r_t + γ·V(s_{t+1})·(1 − d_t) − V(s_t)
/// A_t = δ_t + γλ·(1 − d_t)·A_{t+1}          (A_n = 0)
/// R_t = A_t + V(s_t)
/// ```
///
/// so where the fragment's last step ended an episode the bootstrap is masked out.
/// `values` are the rollout-time values.
///
/// # Panics
/// If the slices differ in length.
#[allow(clippy::too_many_arguments)]
pub fn compute_gae<T: Float>(
    rewards: &[T],
    values: &[T],
    dones: &[bool],
    bootstrap_value: T,
    gamma: T,
    lambda: T,
    advantages: &mut [T],
    returns: &mut [T],
) {
    let n = rewards.len();
    assert!(
        values.len() == n && dones.len() == n && advantages.len() == n && returns.len() == n,
        "compute_gae: all slices must have the rollout length"
    );
    let mut next_value = bootstrap_value;
    let mut next_adv = T::zero();
    for t in (0..n).rev() {
        let not_done = if dones[t] { T::zero() } else { T::one() };
        let delta = rewards[t] + gamma * next_value * not_done - values[t];
        let adv = delta + gamma * lambda * not_done * next_adv;
        advantages[t] = adv;
        returns[t] = adv + values[t];
        next_value = values[t];
        next_adv = adv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(dones: [bool; 3]) -> ([f64; 3], [f64; 3]) {
        let (mut a, mut r) = ([0.0; 3], [0.0; 3]);
        compute_gae(
            &[1.0, 2.0, 3.0],
            &[0.5, 1.0, 2.0],
            &dones,
            4.0,
            0.5,
            0.5,
            &mut a,
            &mut r,
        );
        (a, r)
    }

    #[test]
    fn hand_worked_episode_end_inside_fragment() {
        // γ = λ = 0.5 (γλ = 0.25), r = [1, 2, 3], V = [0.5, 1, 2], V(s_3) = 4, step 1 ends.
        // t=2 (not done): δ = 3 + 0.5·4 − 2 = 3;           A = 3.
        // t=1 (done):     δ = 2 + 0 − 1 = 1;               A = 1 (nothing carried over).
        // t=0:            δ = 1 + 0.5·1 − 0.5 = 1;         A = 1 + 0.25·1 = 1.25.
        // R = A + V = [1.75, 2, 5].
        let (a, r) = run([false, true, false]);
        assert_eq!(a, [1.25, 1.0, 3.0]);
        assert_eq!(r, [1.75, 2.0, 5.0]);
    }

    #[test]
    fn hand_worked_last_step_done_masks_bootstrap() {
        // Same numbers, the fragment's last step ends an episode: V(s_3) = 4 must be ignored.
        // t=2 (done): δ = 3 − 2 = 1;                       A = 1.
        // t=1:        δ = 2 + 0.5·2 − 1 = 2;               A = 2 + 0.25·1 = 2.25.
        // t=0:        δ = 1 + 0.5·1 − 0.5 = 1;             A = 1 + 0.25·2.25 = 1.5625.
        // R = [2.0625, 3.25, 3].
        let (a, r) = run([false, false, true]);
        assert_eq!(a, [1.5625, 2.25, 1.0]);
        assert_eq!(r, [2.0625, 3.25, 3.0]);
    }

    #[test]
    fn lambda_one_gives_discounted_return_minus_value() {
        // λ = 1, no dones: A_0 = Σ γ^k r_k + γ^n V_n − V_0 (Monte Carlo with bootstrap).
        // r = [1, 1], γ = 0.5, V = [0, 0], V_2 = 8: A_0 = 1 + 0.5 + 0.25·8 = 3.5, A_1 = 1 + 4 = 5.
        let (mut a, mut r) = ([0.0; 2], [0.0; 2]);
        compute_gae(
            &[1.0, 1.0],
            &[0.0, 0.0],
            &[false, false],
            8.0,
            0.5,
            1.0,
            &mut a,
            &mut r,
        );
        assert_eq!(a, [3.5, 5.0]);
        assert_eq!(r, a);
    }
}
