"""Copy a classification model file with another decision rule, for closed-loop comparisons.

The rule a model file carries (``config["decision"]``) is chosen on validation data by
``learning.calibration``. To ask the closed loop on the training rooms which rule drives best,
``proxmap navigate --models DIR`` needs one model folder per rule; this writes such a copy, with
the weights unchanged and the rule it replaced kept under ``decision["replaced"]``:

    python scripts/rule_variant.py models/proxmap_laser.pt --occupied 0.8 --free 0.3 \
        --out runs/lchoice/occ80_free30/proxmap_laser.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from proxmap_ros.core.completion import DecisionRule  # noqa: E402
from proxmap_ros.learning.checkpoint import (  # noqa: E402
    CheckpointError,
    build_from_config,
    read_checkpoint,
    save_checkpoint,
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="classification model file to copy")
    parser.add_argument("--occupied", type=float, required=True, help="occupied if P(occ) >= this")
    parser.add_argument("--free", type=float, required=True, help="else free if P(free) >= this")
    parser.add_argument("--out", type=Path, required=True, help="the copy's path")
    args = parser.parse_args(argv)
    try:
        rule = DecisionRule(occupied_min_p=args.occupied, free_min_p=args.free)
        payload = read_checkpoint(args.model)
        config = dict(payload["config"])
        if config.get("task") != "classification":
            raise CheckpointError(f"{args.model}: a {config.get('task')} model has no rule to set")
        model = build_from_config(args.model, config["network"], payload["state_dict"])
        old = {k: v for k, v in (config.get("decision") or {}).items() if k != "reliability"}
        config["decision"] = {
            **rule.to_config(),
            "chosen": "set by hand for a closed-loop comparison (scripts/rule_variant.py)",
            "replaced": old,
        }
        save_checkpoint(args.out, model, config, extra=payload.get("extra"))
    except (CheckpointError, ValueError, OSError) as err:
        print(f"rule_variant: error: {err}", file=sys.stderr)
        return 2
    rule_text = f"occupied if P(occ) >= {args.occupied:.2f}, free if P(free) >= {args.free:.2f}"
    print(f"{args.out}: {rule_text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
