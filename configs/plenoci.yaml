# PlenoCI feature preset (paper sec. 3.2): fixed across every scene and dataset, never tuned per scene.
# Calibrated on the synthetic cases of tests/test_plenoci.py (float32, 64x48, 3x3 array):
#   Lambertian checker plane: lambda2 <= 0.29 everywhere (<= 0.15 on its Canny edges)
#   plane over a textured plane: lambda2 >= 0.5 on 86 % of the occluding edge's Canny pixels (max ~10)
#   high-degree SH highlight: lambda2 up to ~2.3; a uniform Lambertian plane stays below 0.02
# Units: derivatives per radian, spatial ones scaled by the median depth; windows in pixels / array steps.
# Departures from the paper (switchable, documented as ours):
# - array_spacing: median_depth (ours) spaces the 3x3 array by baseline_px pixels of disparity at each view's median
#   depth; the paper uses one fixed spacing and gives no value. Kept as the default because a world-unit spacing
#   means a different disparity in every view and scene (each pair is normalised on its own scale), tau2 above was
#   set with median_depth. Calib split (seed-2026 suite, 96x72 CPU models, 2026-12-17; BENCHMARKS.md): 'fixed' at
#   spacing 0.014 (the calib median of D / fx in the normalised frame) gives the same mIoU, balanced accuracy and FPR
#   on all 12 pairs (PlenoCI only moves w_geo, e.g. 0.650 -> 0.654; the binary masks do not depend on it), so the
#   calib split cannot tell them apart and median_depth stays for the reason above (the same disparity at any
#   resolution). `benchmarks/score_pairs.py --plenoci-set array_spacing=fixed --plenoci-set spacing=...` reruns it.
# - tau2 / temperature were set on the synthetic cases of tests/test_plenoci.py, i.e. on what the tests assert.
#   ns-plenoci-calibrate re-fits both on the calibration split (they only change w_geo of the PlenoCI rays) and
#   writes them into its preset's plenoci: section, which ns-plenoci-diff --thresholds applies over this file.
plenoci:
  array_size: 3        # 3x3 camera array (local light field)
  baseline_px: 1.0     # array spacing: 1 px of disparity at the median rendered depth
  array_spacing: median_depth  # ours; 'fixed' = the paper's fixed spacing (sec. 3.2), `spacing` world units
  spacing: 0.02        # used only with array_spacing: fixed (the paper gives no value)
  sigma_s: 1.0         # omega_s, array steps
  sigma_d: 1.0         # omega_d, pixels
  window_s: 1.0        # w_s, array steps
  window_d: 1.5        # w_d, pixels
  tau2: 0.5            # threshold on lambda2
  temperature: 0.1     # T in e = sigmoid((lambda2 - tau2) / T)
  canny_low: 50
  canny_high: 120
  min_alpha: 0.5
  tangent: camera
  backend: auto
  culling: gsplat     # render with gsplat's culling and tile lists, as plenoci-splat trains (render(culling=...))
