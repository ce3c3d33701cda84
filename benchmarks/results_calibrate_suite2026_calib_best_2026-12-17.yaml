# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/suite_data/calib (12 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /tmp/s6/calib_preset_b.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.15
  tau_inst_geo: 0.05
  tau_anc: 0.3
  tau_anc_geo: 0.02
  tau_geo: 0.5
  tau_wgeo: 0.5
  tau_mask: 0.3
  min_opacity: 0.0
instance_check:
  max_largest_share: 0.9
  split_large_share: 1.0
plenoci:
  tau2: 0.25
  temperature: 0.05
provenance:
  fitted_by: ns-plenoci-calibrate (grid search over each pair's saved evidence, plenoci_ns/change/grid.py)
  command: ns-plenoci-calibrate --pairs /work/wt/suite_data/calib --runs /tmp/s6/calib_out/runs --work /tmp/s6/calib_work
    --output /tmp/s6/calib_preset_b.yaml --device cpu --no-compare-rgb-error --grid split_large_share 1.0 --selection
    best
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
      - 0.9475
      - 0.9141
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
      - 0.818
      - 0.7066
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
      - 0.6578
      - 0.6639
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
      - 0.8704
      - 0.8862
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
      - 0.8244
      - 0.7716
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
      - 0.8957
      - 0.8325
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
      - 0.8673
      - 0.88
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
      - 0.6774
      - 0.8633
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
      - 0.7817
      - 0.7838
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
      - 0.8349
      - 0.8678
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
      - 0.758
      - 0.8275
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
      - 0.7487
      - 0.4002
  features:
  - fallback:zncc7x7+hog2x2x8+chroma3
  evidence:
    rgb_error: channel_mean
    w_rgb: 0.5
    w_feat: 0.5
  date: '2026-12-17 07:34:44'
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
      tau_inst: 0.15
      tau_anc: 0.3
      tau_mask: 0.3
      min_opacity: 0.0
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.7332
      balanced_accuracy: 0.8889
      fpr_pct: 0.0
      n_change: 9
      n_no_change: 3
      n_pairwise2d: 1
    best_in_sample_detection_row:
      tau_inst: 0.15
      tau_anc: 0.3
      tau_mask: 0.3
      min_opacity: 0.0
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.7332
      balanced_accuracy: 0.8889
      fpr_pct: 0.0
      n_change: 9
      n_no_change: 3
      n_pairwise2d: 1
  score:
    miou: 0.7332
    balanced_accuracy: 1.0
    fpr_pct: 0.0
    n_change: 9
    n_no_change: 3
  score_per_pair:
    calib_00_move:
      kind: change
      fpr_pct: 6.0426
      miou: 0.038
      f1: 0.069
      balanced_accuracy: 1.0
      path: pairwise2d
    calib_01_add:
      kind: change
      fpr_pct: 1.9468
      miou: 0.9827
      f1: 0.9912
      balanced_accuracy: 1.0
      path: instances
    calib_02_remove:
      kind: change
      fpr_pct: 5.9636
      miou: 0.9714
      f1: 0.9851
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
      fpr_pct: 0.871
      miou: 0.9554
      f1: 0.9764
      balanced_accuracy: 1.0
      path: instances
    calib_05_multi:
      kind: change
      fpr_pct: 1.8795
      miou: 0.6984
      f1: 0.8061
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
      miou: 0.9909
      f1: 0.9954
      balanced_accuracy: 1.0
      path: instances
    calib_09_multi:
      kind: change
      fpr_pct: 0.7645
      miou: 0.2616
      f1: 0.3803
      balanced_accuracy: 1.0
      path: instances
    calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_11_remove:
      kind: change
      fpr_pct: 2.4084
      miou: 0.7003
      f1: 0.7518
      balanced_accuracy: 1.0
      path: instances
  leave_one_pair_out:
    note: 'each calib pair scored with the detection thresholds fitted on the other pairs: an estimate, from the
      calib split alone, of the score on pairs the fit has not seen; the gap to score.miou is the overfit'
    miou: 0.6793
    fpr_pct: 0.0
    per_pair:
      calib_00_move:
        miou: 0.038
        fpr_pct: null
      calib_01_add:
        miou: 0.9827
        fpr_pct: null
      calib_02_remove:
        miou: 0.9714
        fpr_pct: null
      calib_03_repaint:
        miou: 1.0
        fpr_pct: null
      calib_04_retexture:
        miou: 0.9554
        fpr_pct: null
      calib_05_multi:
        miou: 0.6984
        fpr_pct: null
      calib_06_none:
        miou: null
        fpr_pct: 0.0
      calib_07_relit:
        miou: null
        fpr_pct: 0.0
      calib_08_move:
        miou: 0.5061
        fpr_pct: null
      calib_09_multi:
        miou: 0.2616
        fpr_pct: null
      calib_10_none:
        miou: null
        fpr_pct: 0.0
      calib_11_remove:
        miou: 0.7003
        fpr_pct: null
  global_preset_score:
    miou: 0.3676
    balanced_accuracy: 1.0
    fpr_pct: 0.0
    n_change: 9
    n_no_change: 3
  departures:
    rgb_error:
      channel_mean:
        miou: 0.7332
        balanced_accuracy: 1.0
        fpr_pct: 0.0
        n_change: 9
        n_no_change: 3
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): 0.8889
    best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule): 0.8279
    split_large_share (1.0 = off, the paper):
      '1.0': 0.7332
    max_largest_share (1.0 = never the 2D fallback):
      '0.9': 0.7332
      '0.95': 0.729
      '1.0': 0.729
  seconds: 392.7
