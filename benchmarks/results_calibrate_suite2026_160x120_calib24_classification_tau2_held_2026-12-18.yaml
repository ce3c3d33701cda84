# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/suite160_c24/calib (24 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /work/wt/s18/cal_cls2/change.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.1
  tau_inst_geo: 0.05
  tau_anc: 0.2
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
  command: ns-plenoci-calibrate --pairs /work/wt/suite160_c24/calib --diffs /work/wt/s18/c24/diff_all --output /work/wt/s18/cal_cls2/change.yaml
    --device cpu --no-compare-rgb-error --grid min_opacity 0.05 --grid score_prior 10 --grid score_relative 1 --grid
    split_large_share 1.0 --grid max_largest_share 0.9 --grid tau_inst 0.1 --grid tau_anc 0.2 --grid tau_mask 0.5
    --grid tau2 0.5 --grid temperature 0.1
  split: /work/wt/suite160_c24/calib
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
    calib_00_move:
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
      - 0.3583
      - 0.2967
    calib_01_add:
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
      - 0.1492
      - 0.1965
    calib_02_remove:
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
      - 0.4473
      - 0.4785
    calib_03_repaint:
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
      - 0.3204
      - 0.2746
    calib_04_retexture:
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
      - 0.249
      - 0.3241
    calib_05_multi:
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
      - 0.2098
      - 0.2751
    calib_06_none:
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
      - 0.3357
      - 0.3473
    calib_07_relit:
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
      - 0.2994
      - 0.3208
    calib_08_move:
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
      - 0.3504
      - 0.3181
    calib_09_multi:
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
      - 0.168
      - 0.355
    calib_10_none:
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
      - 0.3564
      - 0.1657
    calib_11_remove:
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
      - 0.5206
      - 0.2214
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
      - 0.1851
      - 0.2583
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
      - 0.3882
      - 0.383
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
      - 0.1788
      - 0.3147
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
      - 0.2595
      - 0.1669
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
      - 0.2885
      - 0.3502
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
      - 0.43
      - 0.4387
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
      - 0.3372
      - 0.288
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
      - 0.4032
      - 0.4437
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
      - 0.4047
      - 0.3975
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
      - 0.1956
      - 0.1537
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
      - 0.3727
      - 0.3605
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
      - 0.3428
      - 0.4721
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
  date: '2026-12-18 18:51:04'
  host: vm
  objective: 'detection: max mean binary mIoU over change pairs s.t. mean no-change FPR <= 0.05 % (selection ''best'');
    classification: max mean balanced accuracy'
  grid:
    tau_inst:
    - 0.1
    tau_anc:
    - 0.2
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
    - 0.1
    - 0.2
    - 0.3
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
    tau_vac:
    - 0.1
    - 0.2
    - 0.3
    - 0.5
    - 1.01
    vacancy_radius:
    - 1.0
    - 2.0
    - 3.0
    max_largest_share:
    - 0.9
    split_large_share:
    - 1.0
  selection:
    rule: best
    selected_detection_row:
      tau_inst: 0.1
      tau_anc: 0.2
      min_opacity: 0.05
      score_prior: 10.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.7894
      balanced_accuracy: 0.9297
      fpr_pct: 0.0
      n_change: 18
      n_no_change: 6
      n_pairwise2d: 0
    best_in_sample_detection_row:
      tau_inst: 0.1
      tau_anc: 0.2
      min_opacity: 0.05
      score_prior: 10.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.7894
      balanced_accuracy: 0.9297
      fpr_pct: 0.0
      n_change: 18
      n_no_change: 6
      n_pairwise2d: 0
  score:
    miou: 0.7894
    balanced_accuracy: 0.9916
    fpr_pct: 0.0
    n_change: 18
    n_no_change: 6
  score_per_pair:
    calib_00_move:
      kind: change
      fpr_pct: 0.8682
      miou: 0.8231
      f1: 0.9002
      balanced_accuracy: 1.0
      path: instances
    calib_01_add:
      kind: change
      fpr_pct: 2.1702
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    calib_02_remove:
      kind: change
      fpr_pct: 6.2487
      miou: 0.9395
      f1: 0.9677
      balanced_accuracy: 1.0
      path: instances
    calib_03_repaint:
      kind: change
      fpr_pct: 2.0611
      miou: 0.9364
      f1: 0.9661
      balanced_accuracy: 1.0
      path: instances
    calib_04_retexture:
      kind: change
      fpr_pct: 1.0351
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    calib_05_multi:
      kind: change
      fpr_pct: 2.5756
      miou: 0.8085
      f1: 0.8849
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
      fpr_pct: 2.7695
      miou: 0.9976
      f1: 0.9988
      balanced_accuracy: 1.0
      path: instances
    calib_09_multi:
      kind: change
      fpr_pct: 2.698
      miou: 0.7069
      f1: 0.8054
      balanced_accuracy: 1.0
      path: instances
    calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_11_remove:
      kind: change
      fpr_pct: 2.8126
      miou: 0.8238
      f1: 0.8285
      balanced_accuracy: 1.0
      path: instances
    calib_12_move:
      kind: change
      fpr_pct: 4.0601
      miou: 0.5851
      f1: 0.7352
      balanced_accuracy: 0.9653
      path: instances
    calib_13_add:
      kind: change
      fpr_pct: 2.7579
      miou: 0.9559
      f1: 0.9771
      balanced_accuracy: 1.0
      path: instances
    calib_14_remove:
      kind: change
      fpr_pct: 9.8347
      miou: 0.0691
      f1: 0.1118
      balanced_accuracy: 0.9726
      path: instances
    calib_15_repaint:
      kind: change
      fpr_pct: 1.5869
      miou: 0.9981
      f1: 0.999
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
      fpr_pct: 5.7533
      miou: 0.8836
      f1: 0.9365
      balanced_accuracy: 0.9574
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
      fpr_pct: 4.2586
      miou: 0.9618
      f1: 0.9799
      balanced_accuracy: 0.9627
      path: instances
    calib_21_multi:
      kind: change
      fpr_pct: 2.9024
      miou: 0.9633
      f1: 0.9805
      balanced_accuracy: 1.0
      path: instances
    calib_22_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    calib_23_remove:
      kind: change
      fpr_pct: 3.1837
      miou: 0.7569
      f1: 0.8451
      balanced_accuracy: 1.0
      path: instances
  leave_one_pair_out:
    note: 'each calib pair scored with the detection thresholds fitted on the other pairs: an estimate, from the
      calib split alone, of the score on pairs the fit has not seen; the gap to score.miou is the overfit'
    miou: 0.7894
    fpr_pct: 0.0
    per_pair:
      calib_00_move:
        miou: 0.8231
        fpr_pct: null
      calib_01_add:
        miou: 1.0
        fpr_pct: null
      calib_02_remove:
        miou: 0.9395
        fpr_pct: null
      calib_03_repaint:
        miou: 0.9364
        fpr_pct: null
      calib_04_retexture:
        miou: 1.0
        fpr_pct: null
      calib_05_multi:
        miou: 0.8085
        fpr_pct: null
      calib_06_none:
        miou: null
        fpr_pct: 0.0
      calib_07_relit:
        miou: null
        fpr_pct: 0.0
      calib_08_move:
        miou: 0.9976
        fpr_pct: null
      calib_09_multi:
        miou: 0.7069
        fpr_pct: null
      calib_10_none:
        miou: null
        fpr_pct: 0.0
      calib_11_remove:
        miou: 0.8238
        fpr_pct: null
      calib_12_move:
        miou: 0.5851
        fpr_pct: null
      calib_13_add:
        miou: 0.9559
        fpr_pct: null
      calib_14_remove:
        miou: 0.0691
        fpr_pct: null
      calib_15_repaint:
        miou: 0.9981
        fpr_pct: null
      calib_16_retexture:
        miou: 0.0
        fpr_pct: null
      calib_17_multi:
        miou: 0.8836
        fpr_pct: null
      calib_18_none:
        miou: null
        fpr_pct: 0.0
      calib_19_relit:
        miou: null
        fpr_pct: 0.0
      calib_20_move:
        miou: 0.9618
        fpr_pct: null
      calib_21_multi:
        miou: 0.9633
        fpr_pct: null
      calib_22_none:
        miou: null
        fpr_pct: 0.0
      calib_23_remove:
        miou: 0.7569
        fpr_pct: null
  classification_leave_out:
    note: each pair's geo/app balanced accuracy under the classification setting fitted on the other pairs (scenes,
      with several splits); an approximation (grid.classification_leave_one_out)
    balanced_accuracy: 0.9861
  global_preset_score:
    miou: 0.7894
    balanced_accuracy: 0.9297
    fpr_pct: 0.0
    n_change: 18
    n_no_change: 6
  departures:
    rgb_error:
      channel_mean:
        miou: 0.7894
        balanced_accuracy: 0.9916
        fpr_pct: 0.0
        n_change: 18
        n_no_change: 6
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): 0.8153
    best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule): 0.9916
    split_large_share (1.0 = off, the paper):
      '1.0': 0.7894
    max_largest_share (1.0 = never the 2D fallback):
      '0.9': 0.7894
  seconds: 608.4
