"""The geometry and physics every layer shares: the relative state of two aircraft (the
symbols r, rho, eta_l, eta_f, xi_l, xi_f), its dynamics, and the airframe's envelope."""
