# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/suite_data/calib (12 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /tmp/s7/preset_hyb_best.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.25
  tau_inst_geo: 0.05
  tau_anc: 0.3
  tau_anc_geo: 0.02
  tau_geo: 0.5
  tau_wgeo: 0.25
  tau_mask: 0.3
  min_opacity: 0.0
instance_check:
  max_largest_share: 0.8
  split_large_share: 1.0
plenoci:
  tau2: 0.25
  temperature: 0.1
provenance:
  fitted_by: ns-plenoci-calibrate (grid search over each pair's saved evidence, plenoci_ns/change/grid.py)
  command: ns-plenoci-calibrate --pairs /work/wt/suite_data/calib --runs /tmp/s7/calib_hyb/runs --work /tmp/s7/cal_hyb_work
    --output /tmp/s7/preset_hyb_best.yaml --device cpu --no-compare-rgb-error --grid split_large_share 1.0
  split: /work/wt/suite_data/calib
  pairs:
  - calib_00_move
  - calib_01_add
  - calib_02_remove
  - calib_03_repaint
  - calib_04_retexture
  - calib_05_multi
  - calib_06_none
  - calib_07_relit
  - calib_08_move
  - calib_09_multi
  - calib_10_none
  - calib_11_remove
  seed: 0
  model_settings:
    calib_00_move:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.4609
      - 0.4959
    calib_01_add:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.4141
      - 0.2749
    calib_02_remove:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.5428
      - 0.6088
    calib_03_repaint:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.3887
      - 0.3213
    calib_04_retexture:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.3797
      - 0.4005
    calib_05_multi:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.3786
      - 0.3288
    calib_06_none:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.5666
      - 0.3811
    calib_07_relit:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.4743
      - 0.4756
    calib_08_move:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.4255
      - 0.5249
    calib_09_multi:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.3337
      - 0.4366
    calib_10_none:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.5311
      - 0.4195
    calib_11_remove:
      before:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 3000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 96
      - 72
      n_gaussians:
      - 3000
      - 3000
      largest_share:
      - 0.5643
      - 0.3469
  features:
  - fallback:zncc7x7+hog2x2x8+chroma3
  evidence:
    rgb_error: channel_mean
    w_rgb: 0.5
    w_feat: 0.5
  date: '2026-12-17 10:44:49'
  host: vm
  objective: 'detection: max mean binary mIoU over change pairs s.t. mean no-change FPR <= 0.05 % (selection ''best'');
    classification: max mean balanced accuracy'
  grid:
    tau_inst:
    - 0.05
    - 0.08
    - 0.1
    - 0.12
    - 0.15
    - 0.18
    - 0.2
    - 0.25
    - 0.3
    - 0.4
    tau_anc:
    - 0.0
    - 0.005
    - 0.01
    - 0.02
    - 0.05
    - 0.1
    - 0.2
    - 0.3
    - 0.4
    tau_mask:
    - 0.3
    - 0.4
    - 0.5
    - 0.6
    - 0.7
    - 0.8
    min_opacity:
    - 0.0
    - 0.01
    - 0.05
    - 0.1
    tau2:
    - 0.25
    - 0.5
    - 1.0
    - 2.0
    temperature:
    - 0.05
    - 0.1
    - 0.2
    tau_inst_geo:
    - 0.05
    - 0.1
    - 0.15
    - 0.2
    - 0.25
    - 0.3
    - 0.4
    tau_geo:
    - 0.5
    - 1.0
    - 2.0
    - 4.0
    tau_wgeo:
    - 0.0
    - 0.25
    - 0.5
    - 0.75
    tau_anc_geo:
    - 0.0
    - 0.02
    - 0.05
    - 0.1
    - 0.2
    - 0.3
    - 0.4
    max_largest_share:
    - 0.8
    - 0.85
    - 0.9
    - 0.95
    - 1.0
    split_large_share:
    - 1.0
  selection:
    rule: best
    selected_detection_row:
      tau_inst: 0.25
      tau_anc: 0.3
      tau_mask: 0.3
      min_opacity: 0.0
      split_large_share: 1.0
      max_largest_share: 0.8
      miou: 0.6303
      balanced_accuracy: 0.8571
      fpr_pct: 0.0
      n_change: 9
      n_no_change: 3
      n_pairwise2d: 0
    best_in_sample_detection_row:
      tau_inst: 0.25
      tau_anc: 0.3
      tau_mask: 0.3
      min_opacity: 0.0
      split_large_share: 1.0
      max_largest_share: 0.8
      miou: 0.6303
      balanced_accuracy: 0.8571
      fpr_pct: 0.0
      n_change: 9
      n_no_change: 3
      n_pairwise2d: 0
  score:
    miou: 0.6303
    balanced_accuracy: 1.0
    fpr_pct: 0.0
    n_change: 9
    n_no_change: 3
  score_per_pair:
    calib_00_move:
      kind: change
      fpr_pct: 0.0
      miou: 0.0
      f1: 0.0
      balanced_accuracy: null
      path: instances
    calib_01_add:
      kind: change
      fpr_pct: 1.9643
      miou: 0.9649
      f1: 0.982
      balanced_accuracy: 1.0
      path: instances
    calib_02_remove:
      kind: change
      fpr_pct: 6.0609
      miou: 0.957
      f1: 0.9774
      balanced_accuracy: 1.0
      path: instances
    calib_03_repaint:
      kind: change
      fpr_pct: 1.6568
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    calib_04_retexture:
      kind: change
      fpr_pct: 0.0
      miou: 0.0
      f1: 0.0
      balanced_accuracy: null
      path: instances
    calib_05_multi:
      kind: change
      fpr_pct: 1.9379
      miou: 0.735
      f1: 0.8331
      balanced_accuracy: 1.0
      path: instances
    calib_06_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_07_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_08_move:
      kind: change
      fpr_pct: 2.3551
      miou: 0.9934
      f1: 0.9966
      balanced_accuracy: 1.0
      path: instances
    calib_09_multi:
      kind: change
      fpr_pct: 2.311
      miou: 0.325
      f1: 0.4464
      balanced_accuracy: 1.0
      path: instances
    calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_11_remove:
      kind: change
      fpr_pct: 2.3785
      miou: 0.6973
      f1: 0.7502
      balanced_accuracy: 1.0
      path: instances
  leave_one_pair_out:
    note: 'each calib pair scored with the detection thresholds fitted on the other pairs: an estimate, from the
      calib split alone, of the score on pairs the fit has not seen; the gap to score.miou is the overfit'
    miou: 0.5267
    fpr_pct: 1.1019
    per_pair:
      calib_00_move:
        miou: 0.0
        fpr_pct: null
      calib_01_add:
        miou: 0.9649
        fpr_pct: null
      calib_02_remove:
        miou: 0.957
        fpr_pct: null
      calib_03_repaint:
        miou: 1.0
        fpr_pct: null
      calib_04_retexture:
        miou: 0.0
        fpr_pct: null
      calib_05_multi:
        miou: 0.735
        fpr_pct: null
      calib_06_none:
        miou: null
        fpr_pct: 0.0
      calib_07_relit:
        miou: null
        fpr_pct: 0.0
      calib_08_move:
        miou: 0.5111
        fpr_pct: null
      calib_09_multi:
        miou: 0.325
        fpr_pct: null
      calib_10_none:
        miou: null
        fpr_pct: 3.3058
      calib_11_remove:
        miou: 0.2469
        fpr_pct: null
  global_preset_score:
    miou: 0.5521
    balanced_accuracy: 0.8571
    fpr_pct: 0.1366
    n_change: 9
    n_no_change: 3
  departures:
    rgb_error:
      channel_mean:
        miou: 0.6303
        balanced_accuracy: 1.0
        fpr_pct: 0.0
        n_change: 9
        n_no_change: 3
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): 0.8571
    best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule): 0.9216
    split_large_share (1.0 = off, the paper):
      '1.0': 0.6303
    max_largest_share (1.0 = never the 2D fallback):
      '0.8': 0.6303
      '0.85': 0.6303
      '0.9': 0.6303
      '0.95': 0.6303
      '1.0': 0.6303
  seconds: 2943.6
