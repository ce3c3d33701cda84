# Global threshold preset of ns-plenoci-diff (paper sec. 4.1-4.2), used on every scene unless --grid-search is given.
# The only copy: plenoci_ns.change.gating.Thresholds reads its defaults from this file. ns-plenoci-calibrate writes
# files of this layout (thresholds:, optional plenoci: {tau2, temperature}, provenance:).
# Definitions of anchors, psi and the scores: plenoci_ns/change/gating.py.
# Detection (tau_inst, tau_anc, score_prior, score_relative) was fitted on the seed-2026 suite's CALIB split alone
# (2026-12-17, tenth session; provenance below, BENCHMARKS.md "The instance score's form"): both calib scales
# (96x72 and 128x96 CPU models, 24 pairs), the best mean mIoU over the 18 change pairs within the 0.05 % FPR budget
# on the 6 no-change / relit pairs. The paper's absolute score (score_prior = score_relative = 0) reached 0.291
# there within the budget (0.552 at tau_inst 0.25 / tau_anc 0.2, FPR 0.07 %); this form 0.633 at FPR 0, with
# zero FPR from tau_inst 0.08 up. Leave-one-scene-out on calib (both scales held out together): 0.552.
# Until 2026-12-17 detection was hand-set: tau_inst 0.25, tau_anc 0.02 with the paper's absolute score.
# Classification (tau_inst_geo, tau_anc_geo, tau_geo, tau_wgeo, tau_vac, vacancy_radius) was fitted by
# ns-plenoci-calibrate on the seed-2026 suite's calib split extended to 24 pairs (160x120, 800-step CPU models,
# mask-affinity ids; 2026-12-18, eighteenth session), detection held at the values above and PlenoCI's tau2, T held
# at configs/plenoci.yaml: geo/app balanced accuracy 0.930 (the earlier hand-set values) -> 0.992 in-sample, 0.986
# leave-one-pair-out; the demo pair keeps mIoU 0.935 and balanced accuracy 0.905
# (benchmarks/results_calibrate_suite2026_160x120_calib24_classification_tau2_held_2026-12-18.yaml; BENCHMARKS.md
# "The calib split extended to 24 pairs"). A fit that also moved tau2 to 2.0 scored 0.992 held out but took the demo
# to 0.5 and was not adopted. Until then these were hand-set (tau_inst_geo 0.1, tau_anc_geo 0.02, tau_geo 1.0,
# tau_vac 0.2, vacancy_radius 2.0; tau_wgeo 0.5 is unchanged) on the in-memory scenes of tests/test_change_core.py,
# the trained box pair of tests/test_change_e2e.py and the six Mitsuba --small pairs.
# These thresholds were fitted on models clustered with superpoints of 40 Gaussians. Since 2026-12-23 (twenty-first
# session) the default clustering is superpoints of 8; the thresholds were kept, and on calib the pair scored 0.860
# (calib_04..11), 0.698 (calib_12..23), 0.854 (calib_00..03 at 1600 steps), 0.895 (GPU calib_00..11 at 2000 steps)
# at FPR 0 (BENCHMARKS.md "Superpoints of 8"). Two refits of tau_inst / tau_anc (and score_prior) on superpoint-8
# calib models gained too little to adopt (candidates F and G, same section).
# Since 2026-12-23 (twenty-second session) the changed-anchor gate is on (tau_phi 0.7, phi_sigmas 3, phi_level 0.1;
# candidate P5): chosen by a maximin rule over the standard calib diffs, a dense calib set (seed 2027) and the demo
# (benchmarks/results_decision_rules_phimaximin_s22_2026-12-23.md), confirmed on a dense calib set rendered after
# the rule (seed 2028) and on GPU calib_12..23; every other threshold was kept (BENCHMARKS.md, "Candidate P5").
# Since 2026-12-24 (twenty-third session) the training masks join thin structures (InstanceMaskConfig
# geometric_thin_px 3, geometric_keep_thin 0.5; candidate T): every threshold here was kept; with the new masks the
# preset scores 0.817 on calib_12..23 and 0.870 on calib_04..11 (CPU 800 steps, FPR 0; BENCHMARKS.md "Thin structures
# in the masks"). anchor_fraction_ref (below) stays off: its fit failed leave-one-scene-out ("candidates O, O2").
# Since 2026-12-24 (twenty-sixth session) the geometric masks split at creases of 10 degrees (geometric_crease_deg,
# 15 before; candidate K): every threshold here was kept; with those masks the preset scores 0.807 on calib_12..23
# and 0.927 on calib_04..11 (CPU 800 steps, FPR 0; BENCHMARKS.md "Creases of 10 degrees").
# Since 2026-12-24 (twenty-seventh session) the geometric masks also join touching small segments of one
# chromaticity (geometric_contact_chroma 0.05; candidate KC: a pole and its base): every threshold here was kept;
# with those masks the preset scores 0.881 on calib_12..23 and 0.926 on calib_04..11 (CPU 800 steps, FPR 0;
# BENCHMARKS.md "Poles joined to their bases, on top of K").
# Since 2026-12-24 (thirtieth session) the shading test is on (candidate SH): a changed instance whose Gaussians'
# colours one brightness factor maps onto the other model's nearest ones (a moved shadow) is not a change. Its first
# value, 0.5, was fixed from a screen of calib diagnoses before it was scored, by a rule written first
# (benchmarks/results_decision_rules_shading_s30_2026-12-24.md): on the five calib sets (52 pairs) mIoU 0.785 ->
# 0.785, the relit pair calib_10 of the seed-2033 set FPR 3.53 % -> 0, balanced accuracy unchanged. 0.6 (0.797 on
# those sets) then replaced it by a second rule (..._shading06_s30_...) on a calib set rendered after that rule
# (seed 2034, 12 pairs): off 0.929, 0.5 0.931, 0.6 0.933, FPR 0 for all; every other threshold was kept
# (BENCHMARKS.md "The shading test").
# Since 2026-12-24 (thirty-first session) the colour test is on (candidate CO): a changed instance whose Gaussians
# differ from the other model's nearest ones by less than tau_colour x the pair's mean difference kept its colours
# and is not a change. 1.2 was fixed from a screen and fit on seven calib sets (70 pairs; mIoU 0.816 -> 0.832, FPR 0,
# no set falling up to 1.5) by a rule written before its confirmation data were scored
# (benchmarks/results_decision_rules_colour_s31_2026-12-24.md): seed-2035 calib CPU 0.916 -> 0.927, seed-2033
# calib_08..15 GPU 0.567 -> 0.666, FPR 0; every other threshold was kept (BENCHMARKS.md "The colour test").
# Since 2026-12-25 (thirty-third session) the per-Gaussian trim is on (candidate PG): in a changed instance, a
# Gaussian whose partner in the other model lies within its own extent and has its colour (less than trim_colour x
# the pair's mean difference) is not marked. (A first adoption in the thirty-second session rested on an off-line fit
# that was not exact for a partial mark, and was reverted.) 0.4 was fixed from an exact off-line fit on the twelve
# calib diff sets (85 change pairs; mIoU 0.8404 -> 0.8468, no set losing more than 0.0001, FPR 0; from 0.5 real
# changes lose) by a rule written before its confirmation data were looked at
# (benchmarks/results_decision_rules_trimexact_s33_2026-12-25.md): seed-2038 calib GPU 0.7879 -> 0.7877, FPR 0, and
# one end-to-end diff equal to the off-line figure; every other threshold was kept. On the test split, scored after
# the decision, it lost: CPU 0.886 -> 0.881, GPU 0.871 -> 0.860 (BENCHMARKS.md "The per-Gaussian trim scored exactly").
thresholds:
  tau_inst: 0.1       # instance score s_m (gating.py; with the forms below: relative, with a prior)
  tau_inst_geo: 0.05  # mean PlenoCI-weighted change of an instance (geometric)
  tau_anc: 0.2        # occupancy gate psi = anchors / primitives of the instance
  tau_anc_geo: 0.1    # occupancy gate of the geometric anchors (the paper: = tau_anc; gating.py)
  tau_geo: 0.5        # minimum geometric mass sum w_geo (the paper's value: 1.0)
  tau_wgeo: 0.5       # mean w_geo over the instance's PlenoCI rays (our addition, gating.py; 0 = paper's rule)
  tau_vac: 0.3        # vacancy that makes a changed instance geometric (our addition, gating.py; > 1 = paper's rule)
  vacancy_radius: 1.0 # a Gaussian is vacant beyond this many of its own sigmas from the other model (gating.py)
  tau_mask: 0.5       # rendered change masks threshold (the paper's value)
  min_opacity: 0.05   # primitives below this opacity are not counted in psi's denominator
  score_prior: 10.0   # k pseudo-anchors at the model's median anchor change (ours, gating.py; 0 = the paper's mean)
  score_relative: 1.0 # 1 = instance score minus the model's median anchor change (ours, gating.py; 0 = paper)
  tau_snr: 0.0        # noise-scaled threshold min(tau_inst, tau_snr sigma_t) (ours, gating.py; 0 = off: tau_inst alone)
  tau_phi: 0.7        # minimum changed-anchor fraction phi of a changed instance (ours, gating.py; 0 = off)
  phi_sigmas: 3.0     # an anchor counts in phi when its change exceeds r mu_t by min(phi_level, phi_sigmas sigma_t)
  phi_level: 0.1      # ... (ours, gating.py; candidate P5, BENCHMARKS.md)
  tau_inst_low: 0.0   # second tier: score >= tau_inst_low with phi >= tau_phi_high (ours, gating.py; 0 = off)
  tau_phi_high: 0.95  # ... (read only when tau_inst_low > 0)
  tau_shade: 0.6      # shading test: a changed instance whose colour change one gain explains, q < tau_shade, is light (ours, gating.py; 0 = off)
  tau_colour: 1.2     # colour test: a changed instance whose colours differ from the other model's less than tau_colour x the pair's typical difference kept its colour (ours, gating.py; 0 = off)
  trim_colour: 0.4    # per-Gaussian trim of changed instances: Gaussians that kept place and colour are not marked (ours, gating.py; 0 = off)
  tau_mutual: 0.0     # mutual test: a weak, non-vacant changed instance whose partners the other model does not mark is unmarked (ours, gating.py; 0 = off: it failed its calib fit, BENCHMARKS.md "Candidate MU")
  mutual_score: 0.15  # the mutual test applies only under this score (read only when tau_mutual > 0)
  anchor_fraction_ref: 0.0  # f_ref: on models with fewer anchors per primitive, tau_anc scales down (ours, gating.py; 0 = off)
instance_check:       # plenoci_ns/change/instance_check.py (ours, not the paper's)
  max_largest_share: 0.9  # ids count as collapsed (-> 2D fallback) when one id holds more of the opaque Gaussians
  split_large_share: 1.0  # instances holding more are gated as spatial superpoints (1.0 = never: the paper)
provenance:
  fitted_by: "detection: benchmarks/fit_score_form.py (ns-plenoci-calibrate's off-line re-gating, both calib scales
    at once). Classification (2026-12-18, eighteenth session): ns-plenoci-calibrate on the 24-pair calib split,
    detection, tau2 and T held. Until then classification was hand-set (before ns-plenoci-calibrate existed) and
    kept after ns-plenoci-calibrate's fit on both calib scales
    (benchmarks/results_calibrate_suite2026_calib_both_scales_classification_2026-12-17.yaml: in-sample 0.986,
    held-out 0.870, those values 0.923)"
  split: "detection: the calib split of the seed-2026 suite (ns-plenoci-synth --suite), 12 pairs, at 96x72 and at
    128x96. Classification: calib_00..calib_23 of the same suite at 160x120 (24 pairs; calib_12..23 added
    2026-12-18); until then the scenes of tests/test_change_core.py, tests/test_change_e2e.py and the six
    ns-plenoci-synth --small pairs. The test split was used for neither"
  seed: 2026
  model_settings: "CPU plenoci-splat, 400 steps, hybrid masks; 96x72 cap 3000 Gaussians, 128x96 6000. Re-checked
    on the benchmark's current models (160x120, 12000 Gaussians, 800 steps, 2026-12-18, fifteenth session): in
    this form fit_score_form.py again selects tau_inst 0.1, and the preset scores 0.806 on calib, FPR 0
    (benchmarks/results_fit_score_form_suite2026_160x120_calib_800steps_2026-12-18.json)"
  date: "detection 2026-12-17, classification 2026-12-18"
  score: "calib (fitted on): mean mIoU over the 18 change pairs 0.633, FPR 0 % on the 6 no-change / relit pairs;
    leave-one-scene-out 0.552. With the evidence default of 2026-12-18 (min_other_views 1, thresholds unchanged):
    0.671, FPR 0 (benchmarks/results_score_suite2026_{calib,128x96_calib}_min_other_views_2026-12-18.json). A
    full-grid refit on that evidence (results_calibrate_suite2026_calib_both_scales_min_other_views_2026-12-18.yaml:
    in-sample 0.697, leave-one-scene-out 0.584, against 0.547 for this preset's own procedure on the same evidence)
    was not adopted: on the 160x120 demo pair, which it was not fitted on, it scored mIoU 0.335 against this
    preset's 0.933. Re-checked 2026-12-18 (seventeenth session) on 160x120 calib models with the mask-affinity
    instance ids: a refit of tau_inst x tau_anc x tau_mask ties this preset (calib and leave-one-pair-out mIoU
    0.893, FPR 0; results_calibrate_suite2026_160x120_calib_mask_affinity_detection_2026-12-18.yaml), so it is
    kept. Re-checked 2026-12-18 (eighteenth session) on the calib split extended to 24 pairs (calib_12..23 new):
    this preset scores 0.789 (FPR 0, balanced accuracy 0.930), 0.686 on the 12 new pairs alone; a detection refit
    scored 0.806 in-sample but 0.754 leave-one-pair-out, so it is kept
    (results_calibrate_suite2026_160x120_calib24_detection_2026-12-18.yaml). A classification refit on the same 24
    pairs (0.992 leave-one-pair-out) was vetoed by the demo pair, whose balanced accuracy it took from 0.905 to 0.5
    (results_calibrate_suite2026_160x120_calib24_classification_2026-12-18.yaml). The same fit with tau2 and T
    held (0.986 held out, demo unchanged) was adopted: the classification thresholds above
    (results_calibrate_suite2026_160x120_calib24_classification_tau2_held_2026-12-18.yaml). Test split:
    BENCHMARKS.md"
  evidence: "EvidenceConfig defaults: rgb_error channel_mean, w_rgb = w_feat = 0.5, min_other_views 1 (since
    2026-12-18; the fit above was made with 0 and re-checked with 1); PlenoCI preset configs/plenoci.yaml. Features:
    the fitted figures above used the fallback descriptor with colour weight 1; since 2026-12-18 (fourteenth
    session) the weight is 4 (FeatureConfig.fallback_chroma_weight), thresholds unchanged and re-checked:
    fit_score_form.py on the three calib scales (96x72, 128x96, 160x120; 36 pairs) again selects tau_inst 0.1 /
    tau_anc 0.2 at k = 10, r = 1, mIoU 0.759 at FPR 0 (weight 1: 0.700), leave-one-scene-out 0.746 (0.631)
    (benchmarks/results_fit_score_form_suite2026_calib_three_scales_chroma4_2026-12-18.json)"
# Departures from the paper in the evidence and gating this preset goes with (each switchable):
# - score_prior, score_relative (above): the instance score s_m = (sum dbar + k mu) / (|A^m| + k) - r mu, mu the
#   model's median anchor change; k = r = 0 is the paper's mean. Fitted with tau_inst and tau_anc (header).
# - tau_wgeo (above): our gate; 0 is the paper's rule (sec. 4.2 has only tau_inst_geo, tau_anc, tau_geo). The
#   24-pair calib fit of 2026-12-18 kept 0.5; with the paper's rule (tau_wgeo 0) its best balanced accuracy was
#   0.815 (0.876 when tau2 was searched too) against 0.992.
# - delta_rgb (EvidenceConfig.rgb_error, eq. 10): 'channel_mean' (ours, default) vs 'l1' (the paper's L1 error =
#   3 x channel_mean). The two differ only in the relative weight of RGB vs features; every threshold here was
#   fitted on channel_mean, so switching it alone would mis-scale them. ns-plenoci-calibrate reports the calib score
#   of both (the ray tables let it re-pool without rendering again).
# - min_other_views (EvidenceConfig, ours, 2026-12-18): rays count only on primitives inside >= 1 training view of
#   the other capture; 0 is the paper's pooling. Calib at this preset: 0.633 -> 0.671 mIoU, FPR 0 (BENCHMARKS.md
#   "Rays on surfaces both captures saw").
# - tau_vac, vacancy_radius (gating.py `counterpart_gap`): ours, set by hand on the seed-2026 suite's calib split
#   (CPU models, hybrid masks, 2026-12-17) with the model's spacing as the unit (median mean distance to 4
#   neighbours): the detected geometric changes had vacancy 0.34-0.95 at radius 2, a flat added on a table 0.06,
#   the repainted panel 0.00 on both sides; 0.2 is the middle of the gap (0.06, 0.34). Test-split figures were not
#   used to set it. Since the tenth session the unit is each Gaussian's own largest sigma (the spacing collapsed on
#   the 160x120 demo models, gating.py says how); radius and tau_vac kept, re-checked on calib (BENCHMARKS.md).
#   tau_vac > 1 switches it off. Since 2026-12-18 both are fitted by ns-plenoci-calibrate on the 24-pair calib split
#   (tau_vac 0.3, radius 1.0) with the other classification thresholds.
# - tau_phi, phi_sigmas, phi_level (gating.py, ours, 2026-12-23): a changed instance needs tau_phi of its anchors
#   above r mu_t by min(phi_level, phi_sigmas sigma_t); tau_phi 0 is the paper's rule. Header and BENCHMARKS.md
#   ("Candidate P5") say how it was chosen. tau_snr (ours) is off: it failed its rule ("candidate S").
# - anchor_fraction_ref (gating.py occupancy_scale, ours, 2026-12-24): on a model with fewer anchors per counted
#   primitive than f_ref, tau_anc and tau_anc_geo scale by f_t / f_ref; 0 is the paper's fixed gate. Off: 0.25 took
#   GPU models of 50,000 Gaussians from 0.501 to 0.656 on six calib pairs but failed leave-one-scene-out; on eight
#   other calib scenes (candidate O3, 2026-12-24) GPU cap 50,000 0.787 -> 0.852, CPU cap 30,000 0.868 unchanged,
#   and its rule asked for a gain on both (BENCHMARKS.md).
# - PlenoCI rays R_0 u R_1 are a set (one ray per displaced pixel, as edge rays); before 2026-12-15 pixels in both
#   models' masks were counted twice in the mass and mean w_geo. A bug fix, not a switch.
