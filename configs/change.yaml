# Global threshold preset of ns-plenoci-diff (paper sec. 4.1-4.2), used on every scene unless --grid-search is given.
# Definitions of anchors, psi and the scores: plenoci_ns/change/gating.py.
# PROVISIONAL: set from the synthetic-Gaussian test scenes of tests/test_change_core.py; to be recalibrated
# on the trained synthetic pairs (ns-plenoci-synth) once those runs exist.
thresholds:
  tau_inst: 0.2       # mean per-anchor change of an instance
  tau_inst_geo: 0.2   # mean PlenoCI-weighted change of an instance (geometric)
  tau_anc: 0.02       # occupancy gate psi = anchors / primitives of the instance
  tau_geo: 1.0        # minimum geometric mass sum w_geo (the paper's value)
  tau_wgeo: 0.3       # mean w_geo over the instance's PlenoCI rays (our addition, gating.py; 0 = paper's rule)
  tau_mask: 0.5       # rendered change masks threshold (the paper's value)
  min_opacity: 0.05   # primitives below this opacity are not counted in psi's denominator
