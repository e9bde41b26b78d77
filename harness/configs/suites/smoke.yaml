# Meta-World's button-press-topdown alone: the end-to-end check of `harness run --suite smoke`.
extends: metaworld
name: smoke
groups:
  smoke: [button-press-topdown]
paper_groups: [smoke]
