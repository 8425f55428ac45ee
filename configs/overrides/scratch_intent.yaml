# The scratch preset with the leader's intent in its observation: how soon the leader's next
# programme segment starts and the roll, airspeed and climb change it brings (0 without an intent
# in force), broadcast at 2 Hz as the leader FC does. Measured against policies/scratch in
# docs/learning.md ("The leader's intent as an observation"):
#   formation-bridge train --preset scratch --config configs/overrides/scratch_intent.yaml --seed 1
env:
  observation: [sp_fwd_m, sp_right_m, e_along_5m, e_cross_5m, e_along_m, e_cross_m, e_along_rate, e_cross_rate,
                sin_dchi, cos_dchi,
                e_xi, dV, V_f_n, V_l_n, phi_l, phi_f, climb_l, V_err_l,
                intent_soon, intent_droll, intent_dV, intent_dclimb, prev_action]
  leader_intent_hz: 2.0
