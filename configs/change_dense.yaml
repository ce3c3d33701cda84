# Threshold preset for models much denser than the benchmark's: GPU models with well over one Gaussian per pixel of a
# training view (e.g. 50,000 Gaussians at 160x120, or about 200,000 at 320x240). Use:
#   ns-plenoci-diff --before ... --after ... --output ... --thresholds configs/change_dense.yaml
# Only anchor_fraction_ref is set here; every other key keeps the global preset's value (configs/change.yaml).
# What it does (gating.py occupancy_scale, ours): on a model with fewer anchors per counted primitive (f_t) than 0.25,
# the occupancy gates tau_anc and tau_anc_geo scale by f_t / 0.25. Denser models put more primitives on each edge
# ray, so a changed instance's anchor share psi falls below tau_anc, which was fitted on sparser models.
# Evidence (calib only; BENCHMARKS.md "Candidate O3" and "candidates O, O2"):
#   GPU calib_04..11 at cap 50,000: 0.787 -> 0.852, no pair down, FPR 0
#   GPU calib_12..17 at cap 50,000: 0.501 -> 0.656 (calib_12 1.000 -> 0.708)
#   CPU calib_04..11 at cap 30,000: 0.868 -> 0.868, unchanged
#   GPU seed-2042 calib_00..05 at cap 50,000 (H100, 2026-12-25, candidate O4): 0.786 -> 0.742 (calib_04_retexture
#   0.830 -> 0.565, the rest unchanged)
# Not the default: O3's rule asked for a gain on the CPU set as well, and that set did not move; O4 (the same value
# as the default) lost on a third dense set (benchmarks/results_decision_rules_occupancy_o4_s36_2026-12-25.md).
thresholds:
  anchor_fraction_ref: 0.25
provenance:
  fitted_by: "benchmarks/fit_gate.py grid anchor_fraction_ref in {0, 0.2, 0.25, 0.3, 0.35} on 70 calib pairs
    (candidate O2, twenty-third session); confirmed on dense models of eight other calib scenes (candidate O3,
    twenty-fifth session, benchmarks/results_decision_rules_occupancy_o3_s25_2026-12-24.md)"
  split: "seed-2026 suite, calib split only (160x120)"
  date: "2026-12-24"
