# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/suite_data/calib /work/wt/suite128/calib (24 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /tmp/s12/cal_aff/change.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.12
  tau_inst_geo: 0.1
  tau_anc: 0.3
  tau_anc_geo: 0.02
  tau_geo: 1.0
  tau_wgeo: 0.5
  tau_vac: 0.2
  vacancy_radius: 2.0
  tau_mask: 0.5
  min_opacity: 0.0
  score_prior: 0.0
  score_relative: 1.0
instance_check:
  max_largest_share: 0.9
  split_large_share: 1.0
plenoci:
  tau2: 0.5
  temperature: 0.1
provenance:
  fitted_by: ns-plenoci-calibrate (grid search over each pair's saved evidence, plenoci_ns/change/grid.py)
  command: ns-plenoci-calibrate --pairs /work/wt/suite_data/calib /work/wt/suite128/calib --diffs /tmp/s12/calib96/diff_reused_photometric-affine_min_other_views-1
    /tmp/s12/calib128/diff_reused_photometric-affine_min_other_views-1 --output /tmp/s12/cal_aff/change.yaml --device
    cpu --no-compare-rgb-error --grid tau2 0.5 --grid temperature 0.1 --grid tau_inst_geo 0.1 --grid tau_geo 1.0
    --grid tau_wgeo 0.5 --grid tau_anc_geo 0.02 --grid tau_vac 0.2 --grid vacancy_radius 2.0 --grid max_largest_share
    0.9
  split:
  - /work/wt/suite_data/calib
  - /work/wt/suite128/calib
  pairs:
  - suite_data/calib_00_move
  - suite_data/calib_01_add
  - suite_data/calib_02_remove
  - suite_data/calib_03_repaint
  - suite_data/calib_04_retexture
  - suite_data/calib_05_multi
  - suite_data/calib_06_none
  - suite_data/calib_07_relit
  - suite_data/calib_08_move
  - suite_data/calib_09_multi
  - suite_data/calib_10_none
  - suite_data/calib_11_remove
  - suite128/calib_00_move
  - suite128/calib_01_add
  - suite128/calib_02_remove
  - suite128/calib_03_repaint
  - suite128/calib_04_retexture
  - suite128/calib_05_multi
  - suite128/calib_06_none
  - suite128/calib_07_relit
  - suite128/calib_08_move
  - suite128/calib_09_multi
  - suite128/calib_10_none
  - suite128/calib_11_remove
  seed: 0
  model_settings:
    suite_data/calib_00_move:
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
    suite_data/calib_01_add:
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
    suite_data/calib_02_remove:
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
    suite_data/calib_03_repaint:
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
    suite_data/calib_04_retexture:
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
    suite_data/calib_05_multi:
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
    suite_data/calib_06_none:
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
    suite_data/calib_07_relit:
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
    suite_data/calib_08_move:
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
    suite_data/calib_09_multi:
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
    suite_data/calib_10_none:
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
    suite_data/calib_11_remove:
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
    suite128/calib_00_move:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.3472
      - 0.3621
    suite128/calib_01_add:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.3
      - 0.3192
    suite128/calib_02_remove:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.4738
      - 0.5554
    suite128/calib_03_repaint:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.3937
      - 0.3466
    suite128/calib_04_retexture:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.3323
      - 0.4
    suite128/calib_05_multi:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.3102
      - 0.3372
    suite128/calib_06_none:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.4012
      - 0.4618
    suite128/calib_07_relit:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.3765
      - 0.4282
    suite128/calib_08_move:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.4275
      - 0.3394
    suite128/calib_09_multi:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.2644
      - 0.416
    suite128/calib_10_none:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.4565
      - 0.3104
    suite128/calib_11_remove:
      before:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 400
        cap_max: 4000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      resolution:
      - 128
      - 96
      n_gaussians:
      - 6000
      - 6000
      largest_share:
      - 0.5798
      - 0.5244
  features:
  - fallback:zncc7x7+hog2x2x8+chroma3
  evidence:
    w_rgb: 0.5
    w_feat: 0.5
    rgb_error: channel_mean
    displacement_px: 2.0
    min_depth_grad: 0.01
    use_plenoci: true
    photometric: affine
    interior_stride: 0
    min_other_views: 1
  date: '2026-12-18 00:59:08'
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
    - 0.3
    - 0.5
    - 0.7
    min_opacity:
    - 0.0
    - 0.05
    score_prior:
    - 0.0
    - 5.0
    - 10.0
    score_relative:
    - 0.0
    - 1.0
    tau2:
    - 0.5
    temperature:
    - 0.1
    tau_inst_geo:
    - 0.1
    tau_geo:
    - 1.0
    tau_wgeo:
    - 0.5
    tau_anc_geo:
    - 0.02
    tau_vac:
    - 0.2
    vacancy_radius:
    - 2.0
    max_largest_share:
    - 0.9
    split_large_share:
    - 1.0
    - 0.5
  selection:
    rule: best
    selected_detection_row:
      tau_inst: 0.12
      tau_anc: 0.3
      min_opacity: 0.0
      score_prior: 0.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.6927
      balanced_accuracy: 0.9053
      fpr_pct: 0.0
      n_change: 18
      n_no_change: 6
      n_pairwise2d: 0
    best_in_sample_detection_row:
      tau_inst: 0.12
      tau_anc: 0.3
      min_opacity: 0.0
      score_prior: 0.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.6927
      balanced_accuracy: 0.9053
      fpr_pct: 0.0
      n_change: 18
      n_no_change: 6
      n_pairwise2d: 0
  score:
    miou: 0.6927
    balanced_accuracy: 0.9053
    fpr_pct: 0.0
    n_change: 18
    n_no_change: 6
  score_per_pair:
    suite_data/calib_00_move:
      kind: change
      fpr_pct: 0.0
      miou: 0.0
      f1: 0.0
      balanced_accuracy: null
      path: instances
    suite_data/calib_01_add:
      kind: change
      fpr_pct: 4.3904
      miou: 0.3733
      f1: 0.5144
      balanced_accuracy: 0.6953
      path: instances
    suite_data/calib_02_remove:
      kind: change
      fpr_pct: 5.6465
      miou: 0.9275
      f1: 0.9612
      balanced_accuracy: 1.0
      path: instances
    suite_data/calib_03_repaint:
      kind: change
      fpr_pct: 1.6568
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    suite_data/calib_04_retexture:
      kind: change
      fpr_pct: 0.8465
      miou: 0.9899
      f1: 0.9948
      balanced_accuracy: 1.0
      path: instances
    suite_data/calib_05_multi:
      kind: change
      fpr_pct: 1.91
      miou: 0.7322
      f1: 0.8313
      balanced_accuracy: 1.0
      path: instances
    suite_data/calib_06_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    suite_data/calib_07_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    suite_data/calib_08_move:
      kind: change
      fpr_pct: 2.3373
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    suite_data/calib_09_multi:
      kind: change
      fpr_pct: 1.7365
      miou: 0.3552
      f1: 0.4801
      balanced_accuracy: 0.0
      path: instances
    suite_data/calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    suite_data/calib_11_remove:
      kind: change
      fpr_pct: 3.4655
      miou: 0.5038
      f1: 0.552
      balanced_accuracy: 0.9191
      path: instances
    suite128/calib_00_move:
      kind: change
      fpr_pct: 0.5948
      miou: 0.3819
      f1: 0.539
      balanced_accuracy: 0.7762
      path: instances
    suite128/calib_01_add:
      kind: change
      fpr_pct: 1.942
      miou: 0.9608
      f1: 0.9797
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_02_remove:
      kind: change
      fpr_pct: 5.2172
      miou: 0.8663
      f1: 0.9222
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_03_repaint:
      kind: change
      fpr_pct: 3.7904
      miou: 0.6969
      f1: 0.7713
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_04_retexture:
      kind: change
      fpr_pct: 0.9576
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_05_multi:
      kind: change
      fpr_pct: 2.0931
      miou: 0.7043
      f1: 0.8124
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_06_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    suite128/calib_07_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    suite128/calib_08_move:
      kind: change
      fpr_pct: 2.8008
      miou: 0.908
      f1: 0.9419
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_09_multi:
      kind: change
      fpr_pct: 1.3926
      miou: 0.4053
      f1: 0.5368
      balanced_accuracy: 1.0
      path: instances
    suite128/calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    suite128/calib_11_remove:
      kind: change
      fpr_pct: 2.9161
      miou: 0.6626
      f1: 0.6739
      balanced_accuracy: 1.0
      path: instances
  leave_one_pair_out:
    note: 'each calib pair scored with the detection thresholds fitted on the other pairs: an estimate, from the
      calib split alone, of the score on pairs the fit has not seen; the gap to score.miou is the overfit; with
      several splits a scene (pair name) is held out of every split together (leave-one-scene-out)'
    miou: 0.5728
    fpr_pct: 0.1274
    per_pair:
      suite_data/calib_00_move:
        miou: 0.0
        fpr_pct: null
      suite_data/calib_01_add:
        miou: 0.3733
        fpr_pct: null
      suite_data/calib_02_remove:
        miou: 0.9275
        fpr_pct: null
      suite_data/calib_03_repaint:
        miou: 1.0
        fpr_pct: null
      suite_data/calib_04_retexture:
        miou: 0.0
        fpr_pct: null
      suite_data/calib_05_multi:
        miou: 0.7322
        fpr_pct: null
      suite_data/calib_06_none:
        miou: null
        fpr_pct: 0.0
      suite_data/calib_07_relit:
        miou: null
        fpr_pct: 0.7644
      suite_data/calib_08_move:
        miou: 1.0
        fpr_pct: null
      suite_data/calib_09_multi:
        miou: 0.3552
        fpr_pct: null
      suite_data/calib_10_none:
        miou: null
        fpr_pct: 0.0
      suite_data/calib_11_remove:
        miou: 0.5038
        fpr_pct: null
      suite128/calib_00_move:
        miou: 0.3819
        fpr_pct: null
      suite128/calib_01_add:
        miou: 0.9608
        fpr_pct: null
      suite128/calib_02_remove:
        miou: 0.8663
        fpr_pct: null
      suite128/calib_03_repaint:
        miou: 0.6969
        fpr_pct: null
      suite128/calib_04_retexture:
        miou: 0.0
        fpr_pct: null
      suite128/calib_05_multi:
        miou: 0.5364
        fpr_pct: null
      suite128/calib_06_none:
        miou: null
        fpr_pct: 0.0
      suite128/calib_07_relit:
        miou: null
        fpr_pct: 0.0
      suite128/calib_08_move:
        miou: 0.908
        fpr_pct: null
      suite128/calib_09_multi:
        miou: 0.4053
        fpr_pct: null
      suite128/calib_10_none:
        miou: null
        fpr_pct: 0.0
      suite128/calib_11_remove:
        miou: 0.6626
        fpr_pct: null
  classification_leave_out:
    note: each pair's geo/app balanced accuracy under the classification setting fitted on the other pairs (scenes,
      with several splits); an approximation (grid.classification_leave_one_out)
    balanced_accuracy: 0.9053
  global_preset_score:
    miou: 0.6705
    balanced_accuracy: 0.9232
    fpr_pct: 0.0
    n_change: 18
    n_no_change: 6
  departures:
    rgb_error:
      channel_mean:
        miou: 0.6927
        balanced_accuracy: 0.9053
        fpr_pct: 0.0
        n_change: 18
        n_no_change: 6
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): null
    best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule): null
    split_large_share (1.0 = off, the paper):
      '1.0': 0.6927
      '0.5': 0.6705
    max_largest_share (1.0 = never the 2D fallback):
      '0.9': 0.6927
  seconds: 541.3
