# Preset for plenoci-splat models clustered with superpoints of 2 Gaussians (--pipeline.model.clustering.points-per-superpoint 2
# --pipeline.model.clustering.max-superpoints 16384): ns-plenoci-diff --thresholds configs/change_superpoints2.yaml.
# Not the default (BENCHMARKS.md, "Smaller superpoints ...": it fails five small-scene tests). Fitted on calib_12..23 only.
# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/s20/pairs_12_23 (12 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /work/wt/s20/presetE/change.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.12
  tau_inst_geo: 0.05
  tau_anc: 0.3
  tau_anc_geo: 0.1
  tau_geo: 0.5
  tau_wgeo: 0.5
  tau_vac: 0.3
  vacancy_radius: 1.0
  tau_mask: 0.5
  min_opacity: 0.05
  score_prior: 10.0
  score_relative: 1.0
instance_check:
  max_largest_share: 0.9
  split_large_share: 1.0
plenoci:
  tau2: 0.5
  temperature: 0.1
provenance:
  fitted_by: ns-plenoci-calibrate (grid search over each pair's saved evidence, plenoci_ns/change/grid.py)
  command: ns-plenoci-calibrate --pairs /work/wt/s20/pairs_12_23 --diffs /work/wt/s20/c800c_D/diff_reused --output
    /work/wt/s20/presetE/change.yaml --work /work/wt/s20/presetE/work --grid tau_mask 0.5 --grid min_opacity 0.05
    --grid score_prior 10.0 --grid score_relative 1.0 --grid max_largest_share 0.9 --grid split_large_share 1.0
    --grid tau2 0.5 --grid temperature 0.1 --grid tau_inst_geo 0.05 --grid tau_geo 0.5 --grid tau_wgeo 0.5 --grid
    tau_anc_geo 0.1 --grid tau_vac 0.3 --grid vacancy_radius 1.0
  split: /work/wt/s20/pairs_12_23
  pairs:
  - calib_12_move
  - calib_13_add
  - calib_14_remove
  - calib_15_repaint
  - calib_16_retexture
  - calib_17_multi
  - calib_18_none
  - calib_19_relit
  - calib_20_move
  - calib_21_multi
  - calib_22_none
  - calib_23_remove
  seed: 0
  model_settings:
    calib_12_move:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.0868
      - 0.2378
    calib_13_add:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.1578
      - 0.2626
    calib_14_remove:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.0934
      - 0.2864
    calib_15_repaint:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.1989
      - 0.1908
    calib_16_retexture:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.232
      - 0.2355
    calib_17_multi:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.4507
      - 0.337
    calib_18_none:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.2854
      - 0.2345
    calib_19_relit:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.3911
      - 0.4479
    calib_20_move:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.3563
      - 0.2904
    calib_21_multi:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.1276
      - 0.166
    calib_22_none:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.3914
      - 0.3195
    calib_23_remove:
      before:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 800
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 160
      - 120
      n_gaussians:
      - 12000
      - 12000
      largest_share:
      - 0.3672
      - 0.4699
  features:
  - fallback:zncc7x7+hog2x2x8+chroma3x4
  evidence:
    w_rgb: 0.5
    w_feat: 0.5
    rgb_error: channel_mean
    displacement_px: 2.0
    min_depth_grad: 0.01
    use_plenoci: true
    photometric: none
    interior_stride: 0
    min_other_views: 1
  date: '2026-12-23 17:22:24'
  host: vm
  objective: 'detection: max mean binary mIoU over change pairs s.t. mean no-change FPR <= 0.05 % (selection ''best'');
    classification: max mean balanced accuracy'
  grid:
    tau_inst:
    - 0.03
    - 0.05
    - 0.08
    - 0.1
    - 0.12
    - 0.15
    - 0.2
    - 0.25
    - 0.3
    tau_anc:
    - 0.0
    - 0.02
    - 0.05
    - 0.1
    - 0.2
    - 0.3
    tau_mask:
    - 0.5
    min_opacity:
    - 0.05
    score_prior:
    - 10.0
    score_relative:
    - 1.0
    tau2:
    - 0.5
    temperature:
    - 0.1
    tau_inst_geo:
    - 0.05
    tau_geo:
    - 0.5
    tau_wgeo:
    - 0.5
    tau_anc_geo:
    - 0.1
    tau_vac:
    - 0.3
    vacancy_radius:
    - 1.0
    max_largest_share:
    - 0.9
    split_large_share:
    - 1.0
  selection:
    rule: best
    selected_detection_row:
      tau_inst: 0.12
      tau_anc: 0.3
      min_opacity: 0.05
      score_prior: 10.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.7031
      balanced_accuracy: 0.9945
      fpr_pct: 0.0
      n_change: 9
      n_no_change: 3
      n_pairwise2d: 0
    best_in_sample_detection_row:
      tau_inst: 0.12
      tau_anc: 0.3
      min_opacity: 0.05
      score_prior: 10.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.7031
      balanced_accuracy: 0.9945
      fpr_pct: 0.0
      n_change: 9
      n_no_change: 3
      n_pairwise2d: 0
  score:
    miou: 0.7031
    balanced_accuracy: 0.9945
    fpr_pct: 0.0
    n_change: 9
    n_no_change: 3
  score_per_pair:
    calib_12_move:
      kind: change
      fpr_pct: 4.5403
      miou: 0.5288
      f1: 0.6854
      balanced_accuracy: 0.9638
      path: instances
    calib_13_add:
      kind: change
      fpr_pct: 2.9084
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    calib_14_remove:
      kind: change
      fpr_pct: 10.0193
      miou: 0.0671
      f1: 0.1095
      balanced_accuracy: 1.0
      path: instances
    calib_15_repaint:
      kind: change
      fpr_pct: 1.5834
      miou: 0.9997
      f1: 0.9998
      balanced_accuracy: 1.0
      path: instances
    calib_16_retexture:
      kind: change
      fpr_pct: 0.0
      miou: 0.0
      f1: 0.0
      balanced_accuracy: null
      path: instances
    calib_17_multi:
      kind: change
      fpr_pct: 5.7257
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 0.9922
      path: instances
    calib_18_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_19_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_20_move:
      kind: change
      fpr_pct: 4.1048
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    calib_21_multi:
      kind: change
      fpr_pct: 2.7976
      miou: 0.9894
      f1: 0.9946
      balanced_accuracy: 1.0
      path: instances
    calib_22_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_23_remove:
      kind: change
      fpr_pct: 3.2904
      miou: 0.743
      f1: 0.8344
      balanced_accuracy: 1.0
      path: instances
  leave_one_pair_out:
    note: 'each calib pair scored with the detection thresholds fitted on the other pairs: an estimate, from the
      calib split alone, of the score on pairs the fit has not seen; the gap to score.miou is the overfit'
    miou: 0.5974
    fpr_pct: 0.0
    per_pair:
      calib_12_move:
        miou: 0.5288
        fpr_pct: null
      calib_13_add:
        miou: 1.0
        fpr_pct: null
      calib_14_remove:
        miou: 0.0671
        fpr_pct: null
      calib_15_repaint:
        miou: 0.9997
        fpr_pct: null
      calib_16_retexture:
        miou: 0.0
        fpr_pct: null
      calib_17_multi:
        miou: 0.8537
        fpr_pct: null
      calib_18_none:
        miou: null
        fpr_pct: 0.0
      calib_19_relit:
        miou: null
        fpr_pct: 0.0
      calib_20_move:
        miou: 1.0
        fpr_pct: null
      calib_21_multi:
        miou: 0.1846
        fpr_pct: null
      calib_22_none:
        miou: null
        fpr_pct: 0.0
      calib_23_remove:
        miou: 0.743
        fpr_pct: null
  classification_leave_out:
    note: each pair's geo/app balanced accuracy under the classification setting fitted on the other pairs (scenes,
      with several splits); an approximation (grid.classification_leave_one_out)
    balanced_accuracy: 0.9945
  global_preset_score:
    miou: 0.6117
    balanced_accuracy: 0.986
    fpr_pct: 0.0
    n_change: 9
    n_no_change: 3
  departures:
    rgb_error:
      channel_mean:
        miou: 0.7031
        balanced_accuracy: 0.9945
        fpr_pct: 0.0
        n_change: 9
        n_no_change: 3
      l1:
        miou: 0.7026
        balanced_accuracy: 0.9944
        fpr_pct: 0.0
        n_change: 9
        n_no_change: 3
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): null
    best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule): null
    split_large_share (1.0 = off, the paper):
      '1.0': 0.7031
    max_largest_share (1.0 = never the 2D fallback):
      '0.9': 0.7031
  seconds: 70.1
