# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/suite_data/calib (12 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /tmp/s5/calib_preset_v3.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.15
  tau_inst_geo: 0.05
  tau_anc: 0.4
  tau_geo: 0.5
  tau_wgeo: 0.5
  tau_mask: 0.3
  min_opacity: 0.05
instance_check:
  max_largest_share: 0.9
  split_large_share: 1.0
plenoci:
  tau2: 0.25
  temperature: 0.05
provenance:
  fitted_by: ns-plenoci-calibrate (grid search over each pair's saved evidence, plenoci_ns/change/grid.py)
  command: ns-plenoci-calibrate --pairs /work/wt/suite_data/calib --runs /tmp/s5/calib_out/runs --work /tmp/s5/calib_work
    --output /tmp/s5/calib_preset_v3.yaml --device cpu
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
      - 0.9415
      - 0.9109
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
      - 0.8262
      - 0.7687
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
      - 0.6164
      - 0.7089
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
      - 0.8373
      - 0.8802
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
      - 0.8139
      - 0.8094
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
      - 0.8838
      - 0.8639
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
      - 0.8057
      - 0.759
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
      - 0.6883
      - 0.7478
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
      - 0.7989
      - 0.7752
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
      - 0.858
      - 0.8283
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
      - 0.7494
      - 0.8232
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
      - 0.7594
      - 0.4059
  features:
  - fallback:zncc7x7+hog2x2x8+chroma3
  evidence:
    rgb_error: channel_mean
    w_rgb: 0.5
    w_feat: 0.5
  date: '2026-12-15 15:59:36'
  host: vm
  objective: 'detection: max mean binary mIoU over change pairs s.t. mean no-change FPR <= 0.05 %; classification:
    max mean balanced accuracy'
  score:
    miou: 0.7371
    balanced_accuracy: 0.8279
    fpr_pct: 0.0
    n_change: 9
    n_no_change: 3
  score_per_pair:
    calib_00_move:
      kind: change
      fpr_pct: 6.0552
      miou: 0.0381
      f1: 0.0691
      balanced_accuracy: 1.0
      path: pairwise2d
    calib_01_add:
      kind: change
      fpr_pct: 1.9493
      miou: 0.9823
      f1: 0.991
      balanced_accuracy: 0.0
      path: instances
    calib_02_remove:
      kind: change
      fpr_pct: 5.9217
      miou: 0.9683
      f1: 0.9836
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
      fpr_pct: 1.9328
      miou: 0.7366
      f1: 0.834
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
      fpr_pct: 2.3577
      miou: 0.989
      f1: 0.9944
      balanced_accuracy: 0.4511
      path: instances
    calib_09_multi:
      kind: change
      fpr_pct: 0.7693
      miou: 0.2644
      f1: 0.3835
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
    miou: 0.701
    fpr_pct: 0.0
    per_pair:
      calib_00_move:
        miou: 0.0381
        fpr_pct: null
      calib_01_add:
        miou: 0.9823
        fpr_pct: null
      calib_02_remove:
        miou: 0.9683
        fpr_pct: null
      calib_03_repaint:
        miou: 1.0
        fpr_pct: null
      calib_04_retexture:
        miou: 0.9554
        fpr_pct: null
      calib_05_multi:
        miou: 0.4732
        fpr_pct: null
      calib_06_none:
        miou: null
        fpr_pct: 0.0
      calib_07_relit:
        miou: null
        fpr_pct: 0.0
      calib_08_move:
        miou: 0.989
        fpr_pct: null
      calib_09_multi:
        miou: 0.2644
        fpr_pct: null
      calib_10_none:
        miou: null
        fpr_pct: 0.0
      calib_11_remove:
        miou: 0.6382
        fpr_pct: null
  global_preset_score:
    miou: 0.3723
    balanced_accuracy: 1.0
    fpr_pct: 0.5594
    n_change: 9
    n_no_change: 3
  departures:
    rgb_error:
      channel_mean:
        miou: 0.7371
        balanced_accuracy: 0.8279
        fpr_pct: 0.0
        n_change: 9
        n_no_change: 3
      l1:
        miou: 0.7371
        balanced_accuracy: 0.8279
        fpr_pct: 0.0
        n_change: 9
        n_no_change: 3
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): 0.8279
    split_large_share (1.0 = off, the paper):
      '1.0': 0.7371
      '0.5': 0.6016
      '0.25': 0.6016
    max_largest_share (1.0 = never the 2D fallback):
      '0.85': 0.5738
      '0.9': 0.7371
      '0.95': 0.7329
      '1.0': 0.7329
  seconds: 603.7
