"""Progress bars on stderr (tqdm), one per stage, fed by the analyses' progress callbacks.

A command opens :class:`Bars` around its work and hands the analysis the callback of what it
reports: rotors of a run (:attr:`~Bars.rotor_callback`), stages of a sensitivity study or an
allocation (:attr:`~Bars.stage_callback`), adaptive blocks and the second pass of the exact
percentiles. Disabled bars give None callbacks, so that the analysis skips them.
"""

from __future__ import annotations

import sys

__all__ = ["Bars", "wanted"]


def wanted(args) -> bool:
    """Progress bars when asked, else only on an interactive terminal and not with -q."""
    return args.progress if args.progress is not None else (sys.stderr.isatty() and not args.quiet)


class Bars:
    """tqdm progress bars on stderr, one per stage, fed by the analyses' progress callbacks."""

    def __init__(self, enabled: bool, desc: str, unit: str = "rotor", total: int | None = None):
        self.enabled, self.desc, self.unit, self.total = enabled, desc, unit, total
        self.bars: dict = {}

    def _bar(self, stage: str, total: int | None, unit: str):
        if stage not in self.bars:
            from tqdm import tqdm

            self.bars[stage] = tqdm(total=total, unit=unit, unit_scale=True, file=sys.stderr, leave=False,
                                    desc=self.desc if stage == "" else f"{self.desc}: {stage}")
        return self.bars[stage]

    def rotors(self, n: int) -> None:
        self._bar("", self.total, self.unit).update(n)

    def stages(self, stage: str, n: int, total: int) -> None:
        self._bar(stage, total, {"model": "row", "analysis": "output"}.get(stage, "step")).update(n)

    def block(self, check) -> None:
        """After an adaptive block: its number and the largest 2·s/δ so far, beside the rotor bar."""
        ratio = "—" if check.worst_ratio is None else f"{check.worst_ratio:.2f}"
        self._bar("", self.total, self.unit).set_postfix_str(
            f"block {check.block}, 2s/δ {ratio}, qualified ±{100 * check.qualified_half_width:.2g} %", refresh=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for bar in self.bars.values():
            bar.close()
        return False

    @property
    def rotor_callback(self):
        return self.rotors if self.enabled else None

    @property
    def stage_callback(self):
        return self.stages if self.enabled else None

    @property
    def block_callback(self):
        return self.block if self.enabled else None

    @property
    def second_pass_callback(self):
        """The exact percentiles' second pass over the rotors (reading back or simulating again)."""
        return (lambda n: self._bar("percentiles, second pass", self.total, self.unit).update(n)) if self.enabled else None
