# Meta-World's button-press-topdown alone: `harness run --suite smoke`, the first command, compares
# H3DP with DP at the `quick` budget (minutes on a laptop), beside the blind control (DP on
# proprioception alone: what acting without seeing achieves); `--budget smoke` is the one-minute
# plumbing check the tests use.
extends: metaworld
name: smoke
groups:
  smoke: [button-press-topdown]
paper_groups: [smoke]
# Meta-World's protocol (top_k 5), but no benchmark of the paper: `--suite all` leaves it out.
benchmark: null
default_budget: quick
default_policies: [h3dp, dp, dp-blind]
