# Global threshold preset of ns-plenoci-diff (paper sec. 4.1-4.2), used on every scene unless --grid-search is given.
# Definitions of anchors, psi and the scores: plenoci_ns/change/gating.py.
# Calibrated once, then fixed: on the in-memory scenes of tests/test_change_core.py and on the trained box pair of
# tests/test_change_e2e.py (CPU, 64x48, classical masks). Measured mean w_geo over an instance's PlenoCI rays:
# moved box 0.77-0.86, repainted box 0.08-0.34 -> tau_wgeo = 0.5. Changed instances scored 0.43-0.46 (tau_inst 0.25),
# unchanged ones 0.01-0.19. Checked on the six path-traced Mitsuba pairs of ns-plenoci-synth --small (CPU models,
# 400 steps, 2026-12-15): tau_inst_geo lowered 0.2 -> 0.1, because the moved block of mixed_move_recolor (mean w_geo
# 0.54, mass 4.9) scored geo 0.14 and came out appearance (balanced accuracy 0.06 -> 0.5); the box pair is unchanged
# by it (0.996), and the mean w_geo gate, not geo, is what keeps repaints appearance (gating.py). Lowering tau_inst
# to 0.18 was rejected: box pair mIoU 0.909 -> 0.401 (the plane flips), for +0.09 on appearance_recolor.
thresholds:
  tau_inst: 0.25      # mean per-anchor change of an instance
  tau_inst_geo: 0.1   # mean PlenoCI-weighted change of an instance (geometric)
  tau_anc: 0.02       # occupancy gate psi = anchors / primitives of the instance
  tau_geo: 1.0        # minimum geometric mass sum w_geo (the paper's value)
  tau_wgeo: 0.5       # mean w_geo over the instance's PlenoCI rays (our addition, gating.py; 0 = paper's rule)
  tau_mask: 0.5       # rendered change masks threshold (the paper's value)
  min_opacity: 0.05   # primitives below this opacity are not counted in psi's denominator
