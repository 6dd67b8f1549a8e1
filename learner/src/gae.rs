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

/// GAE with time-limit truncations bootstrapped explicitly: where `truncated[t]` (the episode
/// was cut by its time limit on step `t`, so `dones[t]` is false there) the next value is
/// `terminal_values[t] = V(s_final)` of the cut episode's last observation, and no advantage
/// flows back across the cut:
///
/// ```text
/// δ_t = r_t + γ·(tr_t ? V_final,t : V(s_{t+1})·(1 − d_t)) − V(s_t)
/// A_t = δ_t + γλ·(1 − d_t)·(1 − tr_t)·A_{t+1}
/// ```
///
/// It equals [`compute_gae`] on rewards `r_t + γ·V_final,t` with `d_t = 1` at the cuts — the
/// fold the actors apply (`quadgain_actor::rollout::Rollout::with_setup`), since the wire
/// format carries no final observation. `terminal_values` entries off the cuts are ignored.
///
/// # Panics
/// If the slices differ in length.
#[allow(clippy::too_many_arguments)]
pub fn compute_gae_truncated<T: Float>(
    rewards: &[T],
    values: &[T],
    dones: &[bool],
    truncated: &[bool],
    terminal_values: &[T],
    bootstrap_value: T,
    gamma: T,
    lambda: T,
    advantages: &mut [T],
    returns: &mut [T],
) {
    let n = rewards.len();
    assert!(
        values.len() == n
            && dones.len() == n
            && truncated.len() == n
            && terminal_values.len() == n
            && advantages.len() == n
            && returns.len() == n,
        "compute_gae_truncated: all slices must have the rollout length"
    );
    let mut next_value = bootstrap_value;
    let mut next_adv = T::zero();
    for t in (0..n).rev() {
        let (next, carry) = if truncated[t] {
            (terminal_values[t], T::zero())
        } else if dones[t] {
            (T::zero(), T::zero())
        } else {
            (next_value, T::one())
        };
        let delta = rewards[t] + gamma * next - values[t];
        let adv = delta + gamma * lambda * carry * next_adv;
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

    #[test]
    fn hand_worked_truncation_bootstraps_the_final_value() {
        // γ = λ = 0.5, r = [1, 2, 3], V = [0.5, 1, 2], V(s_3) = 4; step 1 is cut by the time
        // limit with V(s_final) = 6.
        // t=2:            δ = 3 + 0.5·4 − 2 = 3;            A = 3.
        // t=1 (cut):      δ = 2 + 0.5·6 − 1 = 4;            A = 4 (nothing carried over).
        // t=0:            δ = 1 + 0.5·1 − 0.5 = 1;          A = 1 + 0.25·4 = 2.
        // R = A + V = [2.5, 5, 5].
        let (mut a, mut r) = ([0.0; 3], [0.0; 3]);
        compute_gae_truncated(
            &[1.0, 2.0, 3.0],
            &[0.5, 1.0, 2.0],
            &[false, false, false],
            &[false, true, false],
            &[0.0, 6.0, 0.0],
            4.0,
            0.5,
            0.5,
            &mut a,
            &mut r,
        );
        assert_eq!(a, [2.0, 4.0, 3.0]);
        assert_eq!(r, [2.5, 5.0, 5.0]);
        // The actors' fold: reward r + γ·V_final and done at the cut, through compute_gae.
        let (mut a2, mut r2) = ([0.0; 3], [0.0; 3]);
        compute_gae(
            &[1.0, 2.0 + 0.5 * 6.0, 3.0],
            &[0.5, 1.0, 2.0],
            &[false, true, false],
            4.0,
            0.5,
            0.5,
            &mut a2,
            &mut r2,
        );
        assert_eq!((a2, r2), (a, r));
        // No cut: the same as compute_gae.
        let (mut a3, mut r3) = ([0.0; 3], [0.0; 3]);
        compute_gae_truncated(
            &[1.0, 2.0, 3.0],
            &[0.5, 1.0, 2.0],
            &[false, true, false],
            &[false; 3],
            &[9.0; 3],
            4.0,
            0.5,
            0.5,
            &mut a3,
            &mut r3,
        );
        assert_eq!((a3, r3), run([false, true, false]));
    }
}
