# scratch_intent.yaml plus where the leader is from the follower: the range error (e_r) and the
# leader's bearing from the follower's nose (sin/cos eta_f). Measured in docs/learning.md ("The
# leader's intent as an observation"):
#   formation-bridge train --preset scratch --config configs/overrides/scratch_intent_leader.yaml --seed 1
env:
  observation: [sp_fwd_m, sp_right_m, e_along_5m, e_cross_5m, e_along_m, e_cross_m, e_along_rate, e_cross_rate,
                sin_dchi, cos_dchi, e_r, sin_eta_f, cos_eta_f,
                e_xi, dV, V_f_n, V_l_n, phi_l, phi_f, climb_l, V_err_l,
                intent_soon, intent_droll, intent_dV, intent_dclimb, prev_action]
  leader_intent_hz: 2.0
