"""Which tables `harness report` writes, by name (what `--table` takes), and the paper's comparison
tables among them as specs: their rows as the paper names them, each filled from the first of its
policies or variants that has runs (harness.report.tables.comparison_table). Plain data: the
command line builds its help from it without loading pandas."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ComparisonSpec:
    name: str
    caption: str
    paper_file: str  # ablations | other_tables
    paper_table: str  # the `table` column of that file
    rows: tuple[tuple[str, tuple[str, ...]], ...]  # (row label as in the paper, our policies in preference order)


COMPARISONS = {spec.name: spec for spec in (
    ComparisonSpec("ablation_components", "Ablation on H3DP's hierarchical components (Table 4)", "ablations",
                   "hierarchical_components",
                   (("H3DP", ("h3dp",)), ("w/o depth layering", ("h3dp-no-layering",)),
                    ("w/o hierarchical action", ("h3dp-no-hierarchical",)),
                    ("w/o multi-scale representation", ("h3dp-no-multiscale",)), ("DP (w/ depth)", ("dp_depth",)))),
    ComparisonSpec("ablation_layers", "Ablation on the number of depth layers N (Table 5)", "ablations", "num_layers",
                   tuple((f"N={n}", (f"h3dp-n{n}",)) for n in range(1, 7))),
    ComparisonSpec("gmm_layering", "Depth layering by linear-increasing bins vs. a GMM (Appendix E.3)", "ablations",
                   "gmm_layering", (("H3DP", ("h3dp",)), ("H3DP-GMM", ("h3dp-gmm",)), ("H3DP (N=1)", ("h3dp-n1",)))),
    ComparisonSpec("carp", "Comparison with CARP (Appendix E)", "other_tables", "carp",
                   (("H3DP", ("h3dp",)), ("CARP", ("carp",)), ("DP", ("dp",)))),
    ComparisonSpec("dino", "Comparison with DP using a DINOv2 encoder (Appendix E.4)", "other_tables", "dino",
                   (("H3DP", ("h3dp",)), ("DP", ("dp",)), ("DP-DINOv2", ("dp_dinov2",)))),
    ComparisonSpec("dp3_segmentation", "DP3 with and without ideal point-cloud segmentation (Appendix E.5)",
                   "other_tables", "dp3_segmentation",
                   (("DP3", ("dp3",)), ("DP3 (w/o ideal segmentation)", ("dp3-no-ideal",)))),
    ComparisonSpec("depth_layering_only", "H3DP with depth layering only (Appendix E.6)", "other_tables",
                   "depth_layering_only",
                   (("H3DP (only w/ depth layering)", ("h3dp-layering-only",)), ("DP (w/ depth)", ("dp_depth",)),
                    ("DP3", ("dp3",)))),
)}

TABLE_NAMES = ("summary", "per_task", "expert", *COMPARISONS, "inference_speed")
