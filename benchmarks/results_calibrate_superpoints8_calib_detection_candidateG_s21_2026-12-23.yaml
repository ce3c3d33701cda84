# Threshold preset fitted by ns-plenoci-calibrate on /work/wt/s21/pp/p0003 /work/wt/s21/pp/p0411 /work/wt/s21/pp/p1223 /work/wt/s21/pp/p0011 (36 pairs) -- see provenance.
# Layout of change.yaml; use with ns-plenoci-diff --thresholds /work/wt/s21/presetG/change.yaml. The plenoci: values override
# configs/plenoci.yaml's tau2 and temperature for this preset's diffs.
thresholds:
  tau_inst: 0.12
  tau_inst_geo: 0.05
  tau_anc: 0.1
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
  command: ns-plenoci-calibrate --pairs /work/wt/s21/pp/p0003 /work/wt/s21/pp/p0411 /work/wt/s21/pp/p1223 /work/wt/s21/pp/p0011
    --diffs /work/wt/s21/B8/c1600/diff_reused /work/wt/s21/B8/c800b/diff_reused /work/wt/s21/B8/c800c/diff_reused
    /work/wt/s21/B8/g2000c/diff_reused --output /work/wt/s21/presetG/change.yaml --work /work/wt/s21/presetG/work
    --no-compare-rgb-error --grid score_prior 0.0 5.0 10.0 --grid tau_inst 0.05 0.06 0.07 0.08 0.09 0.1 0.12 0.15
    --grid tau_anc 0.1 0.15 0.2 --grid tau_mask 0.5 --grid min_opacity 0.05 --grid score_relative 1.0 --grid max_largest_share
    0.9 --grid split_large_share 1.0 --grid tau2 0.5 --grid temperature 0.1 --grid tau_inst_geo 0.05 --grid tau_geo
    0.5 --grid tau_wgeo 0.5 --grid tau_anc_geo 0.1 --grid tau_vac 0.3 --grid vacancy_radius 1.0
  split:
  - /work/wt/s21/pp/p0003
  - /work/wt/s21/pp/p0411
  - /work/wt/s21/pp/p1223
  - /work/wt/s21/pp/p0011
  pairs:
  - set0/calib_00_move
  - set0/calib_01_add
  - set0/calib_02_remove
  - set0/calib_03_repaint
  - set1/calib_04_retexture
  - set1/calib_05_multi
  - set1/calib_06_none
  - set1/calib_07_relit
  - set1/calib_08_move
  - set1/calib_09_multi
  - set1/calib_10_none
  - set1/calib_11_remove
  - set2/calib_12_move
  - set2/calib_13_add
  - set2/calib_14_remove
  - set2/calib_15_repaint
  - set2/calib_16_retexture
  - set2/calib_17_multi
  - set2/calib_18_none
  - set2/calib_19_relit
  - set2/calib_20_move
  - set2/calib_21_multi
  - set2/calib_22_none
  - set2/calib_23_remove
  - set3/calib_00_move
  - set3/calib_01_add
  - set3/calib_02_remove
  - set3/calib_03_repaint
  - set3/calib_04_retexture
  - set3/calib_05_multi
  - set3/calib_06_none
  - set3/calib_07_relit
  - set3/calib_08_move
  - set3/calib_09_multi
  - set3/calib_10_none
  - set3/calib_11_remove
  seed: 0
  model_settings:
    set0/calib_00_move:
      before:
        steps: 1600
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 1600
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
      - 0.2099
      - 0.1541
    set0/calib_01_add:
      before:
        steps: 1600
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 1600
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
      - 0.0991
      - 0.0771
    set0/calib_02_remove:
      before:
        steps: 1600
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 1600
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
      - 0.3344
      - 0.3853
    set0/calib_03_repaint:
      before:
        steps: 1600
        cap_max: 12000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cpu
      after:
        steps: 1600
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
      - 0.2525
      - 0.1841
    set1/calib_04_retexture:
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
      - 0.2252
      - 0.2558
    set1/calib_05_multi:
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
      - 0.0892
      - 0.1715
    set1/calib_06_none:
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
      - 0.2838
      - 0.1725
    set1/calib_07_relit:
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
      - 0.2289
      - 0.2537
    set1/calib_08_move:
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
      - 0.24
      - 0.2264
    set1/calib_09_multi:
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
      - 0.0972
      - 0.1594
    set1/calib_10_none:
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
      - 0.1992
      - 0.0666
    set1/calib_11_remove:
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
      - 0.4995
      - 0.2915
    set2/calib_12_move:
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
      - 0.1323
      - 0.22
    set2/calib_13_add:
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
      - 0.2469
    set2/calib_14_remove:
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
      - 0.0911
      - 0.22
    set2/calib_15_repaint:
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
      - 0.1414
      - 0.1048
    set2/calib_16_retexture:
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
      - 0.2435
      - 0.2586
    set2/calib_17_multi:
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
      - 0.3996
      - 0.3702
    set2/calib_18_none:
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
      - 0.1745
      - 0.1845
    set2/calib_19_relit:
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
      - 0.258
      - 0.393
    set2/calib_20_move:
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
      - 0.3398
      - 0.2479
    set2/calib_21_multi:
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
      - 0.0844
      - 0.0564
    set2/calib_22_none:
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
      - 0.318
      - 0.2443
    set2/calib_23_remove:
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
      - 0.1781
      - 0.4227
    set3/calib_00_move:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.2015
      - 0.1602
    set3/calib_01_add:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.1523
      - 0.0672
    set3/calib_02_remove:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.2787
      - 0.3478
    set3/calib_03_repaint:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.1858
      - 0.1522
    set3/calib_04_retexture:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.1139
      - 0.1992
    set3/calib_05_multi:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.0952
      - 0.1599
    set3/calib_06_none:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.236
      - 0.1689
    set3/calib_07_relit:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.1363
      - 0.2091
    set3/calib_08_move:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.2351
      - 0.1945
    set3/calib_09_multi:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.0962
      - 0.2423
    set3/calib_10_none:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.1647
      - 0.0799
    set3/calib_11_remove:
      before:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      after:
        steps: 2000
        cap_max: 20000
        renderer: auto
        sh_degree: 1
        masks: classical
        device: cuda
      resolution:
      - 160
      - 120
      n_gaussians:
      - 20000
      - 20000
      largest_share:
      - 0.3257
      - 0.2502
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
  date: '2026-12-23 19:48:20'
  host: vm
  objective: 'detection: max mean binary mIoU over change pairs s.t. mean no-change FPR <= 0.05 % (selection ''best'');
    classification: max mean balanced accuracy'
  grid:
    tau_inst:
    - 0.05
    - 0.06
    - 0.07
    - 0.08
    - 0.09
    - 0.1
    - 0.12
    - 0.15
    tau_anc:
    - 0.1
    - 0.15
    - 0.2
    tau_mask:
    - 0.5
    min_opacity:
    - 0.05
    score_prior:
    - 0.0
    - 5.0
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
      tau_anc: 0.1
      min_opacity: 0.05
      score_prior: 10.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.8309
      balanced_accuracy: 0.9961
      fpr_pct: 0.0
      n_change: 27
      n_no_change: 9
      n_pairwise2d: 0
    best_in_sample_detection_row:
      tau_inst: 0.12
      tau_anc: 0.1
      min_opacity: 0.05
      score_prior: 10.0
      score_relative: 1.0
      tau_mask: 0.5
      split_large_share: 1.0
      max_largest_share: 0.9
      miou: 0.8309
      balanced_accuracy: 0.9961
      fpr_pct: 0.0
      n_change: 27
      n_no_change: 9
      n_pairwise2d: 0
  score:
    miou: 0.8309
    balanced_accuracy: 0.9961
    fpr_pct: 0.0
    n_change: 27
    n_no_change: 9
  score_per_pair:
    set0/calib_00_move:
      kind: change
      fpr_pct: 0.9323
      miou: 0.6837
      f1: 0.7913
      balanced_accuracy: 1.0
      path: instances
    set0/calib_01_add:
      kind: change
      fpr_pct: 2.4516
      miou: 0.9043
      f1: 0.9484
      balanced_accuracy: 0.9984
      path: instances
    set0/calib_02_remove:
      kind: change
      fpr_pct: 5.5508
      miou: 0.8824
      f1: 0.9363
      balanced_accuracy: 1.0
      path: instances
    set0/calib_03_repaint:
      kind: change
      fpr_pct: 2.0522
      miou: 0.9428
      f1: 0.9697
      balanced_accuracy: 1.0
      path: instances
    set1/calib_04_retexture:
      kind: change
      fpr_pct: 1.0351
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    set1/calib_05_multi:
      kind: change
      fpr_pct: 2.5819
      miou: 0.8084
      f1: 0.8849
      balanced_accuracy: 1.0
      path: instances
    set1/calib_06_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set1/calib_07_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set1/calib_08_move:
      kind: change
      fpr_pct: 2.7749
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    set1/calib_09_multi:
      kind: change
      fpr_pct: 2.6316
      miou: 0.7164
      f1: 0.8129
      balanced_accuracy: 1.0
      path: instances
    set1/calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set1/calib_11_remove:
      kind: change
      fpr_pct: 2.7903
      miou: 0.823
      f1: 0.8281
      balanced_accuracy: 1.0
      path: instances
    set2/calib_12_move:
      kind: change
      fpr_pct: 4.391
      miou: 0.545
      f1: 0.6995
      balanced_accuracy: 0.962
      path: instances
    set2/calib_13_add:
      kind: change
      fpr_pct: 2.9084
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    set2/calib_14_remove:
      kind: change
      fpr_pct: 8.0107
      miou: 0.0852
      f1: 0.1339
      balanced_accuracy: 1.0
      path: instances
    set2/calib_15_repaint:
      kind: change
      fpr_pct: 1.5852
      miou: 0.9986
      f1: 0.9993
      balanced_accuracy: 1.0
      path: instances
    set2/calib_16_retexture:
      kind: change
      fpr_pct: 0.0
      miou: 0.0
      f1: 0.0
      balanced_accuracy: null
      path: instances
    set2/calib_17_multi:
      kind: change
      fpr_pct: 5.803
      miou: 0.9792
      f1: 0.9893
      balanced_accuracy: 0.9959
      path: instances
    set2/calib_18_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set2/calib_19_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set2/calib_20_move:
      kind: change
      fpr_pct: 4.2577
      miou: 0.9617
      f1: 0.9798
      balanced_accuracy: 0.9436
      path: instances
    set2/calib_21_multi:
      kind: change
      fpr_pct: 2.7593
      miou: 0.9998
      f1: 0.9999
      balanced_accuracy: 1.0
      path: instances
    set2/calib_22_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set2/calib_23_remove:
      kind: change
      fpr_pct: 2.0672
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    set3/calib_00_move:
      kind: change
      fpr_pct: 1.0343
      miou: 0.9403
      f1: 0.9682
      balanced_accuracy: 1.0
      path: instances
    set3/calib_01_add:
      kind: change
      fpr_pct: 2.1461
      miou: 0.9946
      f1: 0.9973
      balanced_accuracy: 1.0
      path: instances
    set3/calib_02_remove:
      kind: change
      fpr_pct: 5.5979
      miou: 0.9048
      f1: 0.9494
      balanced_accuracy: 1.0
      path: instances
    set3/calib_03_repaint:
      kind: change
      fpr_pct: 2.0664
      miou: 0.9324
      f1: 0.9638
      balanced_accuracy: 1.0
      path: instances
    set3/calib_04_retexture:
      kind: change
      fpr_pct: 1.0351
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    set3/calib_05_multi:
      kind: change
      fpr_pct: 2.6044
      miou: 0.8103
      f1: 0.8861
      balanced_accuracy: 1.0
      path: instances
    set3/calib_06_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set3/calib_07_relit:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set3/calib_08_move:
      kind: change
      fpr_pct: 2.7749
      miou: 1.0
      f1: 1.0
      balanced_accuracy: 1.0
      path: instances
    set3/calib_09_multi:
      kind: change
      fpr_pct: 2.608
      miou: 0.7095
      f1: 0.8055
      balanced_accuracy: 1.0
      path: instances
    set3/calib_10_none:
      kind: no-change
      fpr_pct: 0.0
      path: instances
    set3/calib_11_remove:
      kind: change
      fpr_pct: 2.7476
      miou: 0.8114
      f1: 0.8221
      balanced_accuracy: 1.0
      path: instances
  leave_one_pair_out:
    note: 'each calib pair scored with the detection thresholds fitted on the other pairs: an estimate, from the
      calib split alone, of the score on pairs the fit has not seen; the gap to score.miou is the overfit; with
      several splits a scene (pair name) is held out of every split together (leave-one-scene-out)'
    miou: 0.7908
    fpr_pct: 0.0
    per_pair:
      set0/calib_00_move:
        miou: 0.6837
        fpr_pct: null
      set0/calib_01_add:
        miou: 0.9043
        fpr_pct: null
      set0/calib_02_remove:
        miou: 0.8824
        fpr_pct: null
      set0/calib_03_repaint:
        miou: 0.9428
        fpr_pct: null
      set1/calib_04_retexture:
        miou: 1.0
        fpr_pct: null
      set1/calib_05_multi:
        miou: 0.8084
        fpr_pct: null
      set1/calib_06_none:
        miou: null
        fpr_pct: 0.0
      set1/calib_07_relit:
        miou: null
        fpr_pct: 0.0
      set1/calib_08_move:
        miou: 1.0
        fpr_pct: null
      set1/calib_09_multi:
        miou: 0.7164
        fpr_pct: null
      set1/calib_10_none:
        miou: null
        fpr_pct: 0.0
      set1/calib_11_remove:
        miou: 0.823
        fpr_pct: null
      set2/calib_12_move:
        miou: 0.545
        fpr_pct: null
      set2/calib_13_add:
        miou: 1.0
        fpr_pct: null
      set2/calib_14_remove:
        miou: 0.0852
        fpr_pct: null
      set2/calib_15_repaint:
        miou: 0.9986
        fpr_pct: null
      set2/calib_16_retexture:
        miou: 0.0
        fpr_pct: null
      set2/calib_17_multi:
        miou: 0.9792
        fpr_pct: null
      set2/calib_18_none:
        miou: null
        fpr_pct: 0.0
      set2/calib_19_relit:
        miou: null
        fpr_pct: 0.0
      set2/calib_20_move:
        miou: 0.9617
        fpr_pct: null
      set2/calib_21_multi:
        miou: 0.1846
        fpr_pct: null
      set2/calib_22_none:
        miou: null
        fpr_pct: 0.0
      set2/calib_23_remove:
        miou: 0.7335
        fpr_pct: null
      set3/calib_00_move:
        miou: 0.9403
        fpr_pct: null
      set3/calib_01_add:
        miou: 0.9946
        fpr_pct: null
      set3/calib_02_remove:
        miou: 0.9048
        fpr_pct: null
      set3/calib_03_repaint:
        miou: 0.9324
        fpr_pct: null
      set3/calib_04_retexture:
        miou: 1.0
        fpr_pct: null
      set3/calib_05_multi:
        miou: 0.8103
        fpr_pct: null
      set3/calib_06_none:
        miou: null
        fpr_pct: 0.0
      set3/calib_07_relit:
        miou: null
        fpr_pct: 0.0
      set3/calib_08_move:
        miou: 1.0
        fpr_pct: null
      set3/calib_09_multi:
        miou: 0.7095
        fpr_pct: null
      set3/calib_10_none:
        miou: null
        fpr_pct: 0.0
      set3/calib_11_remove:
        miou: 0.8114
        fpr_pct: null
  classification_leave_out:
    note: each pair's geo/app balanced accuracy under the classification setting fitted on the other pairs (scenes,
      with several splits); an approximation (grid.classification_leave_one_out)
    balanced_accuracy: 0.9961
  global_preset_score:
    miou: 0.8166
    balanced_accuracy: 0.9944
    fpr_pct: 0.0
    n_change: 27
    n_no_change: 9
  departures:
    rgb_error:
      channel_mean:
        miou: 0.8309
        balanced_accuracy: 0.9961
        fpr_pct: 0.0
        n_change: 27
        n_no_change: 9
    best_balanced_accuracy_with_tau_wgeo_0 (paper's rule): null
    best_balanced_accuracy_with_tau_anc_geo = tau_anc (paper's rule): 0.9961
    split_large_share (1.0 = off, the paper):
      '1.0': 0.8309
    max_largest_share (1.0 = never the 2D fallback):
      '0.9': 0.8309
  seconds: 204.6
