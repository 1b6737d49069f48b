"""The ``coopmanip`` command: ``coopmanip reproduce | train | evaluate | compare``.

It sits in ``baselines`` because that package is the top of the dependency chain
(baselines -> controllers -> coopmanip_env); subcommands import their module only when run, so
``coopmanip reproduce`` does not load PyTorch.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {
        "reproduce": "controllers.reproduce",
        "train": "baselines.train",
        "evaluate": "baselines.evaluate",
        "compare": "baselines.compare",
    }
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        print("usage: coopmanip {" + ",".join(commands) + "} [options]\n")
        print("  reproduce   run the paper's study: Tables I-II, Fig. 2, sensitivity sweep (--sweep)")
        print("  train       train an RL policy (PPO, SAC, TD3) with stable-baselines3")
        print("  evaluate    evaluate a policy (zero, nominal, indirect, direct, rl or a model dir) on a scenario")
        print("  compare     table and plots of every policy against every paper scenario")
        if argv and argv[0] not in ("-h", "--help"):
            print(f"\nunknown command {argv[0]!r}")
            return 2
        return 0
    import importlib

    module = importlib.import_module(commands[argv[0]])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
