# Named ablation variants: a registered policy plus option overrides. Each runs, and is reported,
# as its own method row (`harness run --policies h3dp,h3dp-gmm,...`). Sources: H3DP paper Table 4
# (hierarchical components), Table 5 (number of layers N), Appendix E.3 (GMM layering) and E.6
# (depth layering only).
h3dp-no-layering:      {policy: h3dp, label: "H3DP w/o depth layering", options: {layering: none}}
h3dp-no-multiscale:    {policy: h3dp, label: "H3DP w/o multi-scale", options: {multiscale: false}}
h3dp-no-hierarchical:  {policy: h3dp, label: "H3DP w/o hierarchical action", options: {hierarchical_action: false}}
# Eq. 5 conditions every timestep's loss on the final stage's feature f̂_K; this variant conditions each on
# its own stage's f̂_k instead (docs/design-choices.md, "Training condition"). Not a paper table.
h3dp-stage-condition:  {policy: h3dp, label: "H3DP (train condition: stage)", options: {train_condition: stage}}
h3dp-layering-only:    {policy: h3dp, label: "H3DP depth layering only", options: {multiscale: false, hierarchical_action: false}}
h3dp-gmm:              {policy: h3dp, label: "H3DP (GMM layering)", options: {layering: gmm}}
h3dp-n1:               {policy: h3dp, label: "H3DP (N=1)", options: {n_layers: 1}}
h3dp-n2:               {policy: h3dp, label: "H3DP (N=2)", options: {n_layers: 2}}
h3dp-n3:               {policy: h3dp, label: "H3DP (N=3)", options: {n_layers: 3}}
h3dp-n4:               {policy: h3dp, label: "H3DP (N=4)", options: {n_layers: 4}}
h3dp-n5:               {policy: h3dp, label: "H3DP (N=5)", options: {n_layers: 5}}
h3dp-n6:               {policy: h3dp, label: "H3DP (N=6)", options: {n_layers: 6}}
# DP3 under different segmentation qualities (Appendix E.5, `dp3_segmentation`); `dp3` itself is `ideal`.
dp3-no-ideal:          {policy: dp3, label: "DP3 (no ideal segmentation)", options: {segmentation: no_ideal}}
# The blind control (issue: vision reliance): Diffusion Policy with no visual input, proprioception
# only, the same U-Net, horizons and training. What acting without seeing achieves; its vision
# reliance is 0 by construction. A control, not an ablation: the summary table shows it beside the methods.
dp-blind:              {policy: dp, label: "DP (blind: proprioception only)", options: {use_vision: false}, control: true}
