# PlenoCI feature preset (paper sec. 3.2): fixed across every scene and dataset, never tuned per scene.
# Calibrated on the synthetic cases of tests/test_plenoci.py (float32, 64x48, 3x3 array):
#   Lambertian checker plane: lambda2 <= 0.29 everywhere (<= 0.15 on its Canny edges)
#   plane over a textured plane: lambda2 >= 0.5 on 86 % of the occluding edge's Canny pixels (max ~10)
#   high-degree SH highlight: lambda2 up to ~2.3; a uniform Lambertian plane stays below 0.02
# Units: derivatives per radian, spatial ones scaled by the median depth; windows in pixels / array steps.
plenoci:
  array_size: 3        # 3x3 camera array (local light field)
  baseline_px: 1.0     # array spacing: 1 px of disparity at the median rendered depth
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
