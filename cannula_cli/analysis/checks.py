"""Checking one design file: validation, then every design rule."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..specs.errors import SpecError
from .design_rules import RuleResult, all_rules, design_warnings


@dataclass
class FileCheck:
    path: str
    status: str  # "pass", "fail" or "invalid"
    rules: list[RuleResult] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    lines: dict = field(default_factory=dict)
    warnings: list[RuleResult] = field(default_factory=list)  # a valid design's likely mistakes; they fail nothing

    def problem_lines(self) -> list[str]:
        if self.status == "invalid":
            return self.errors
        out = []
        for r in self.rules:
            if not r.passed:
                line = self.lines.get(r.field)
                where = f"{self.path}:{line}" if line else self.path
                out.append(f"{where}: {r.rule}: {r.message}")
        return out

    def warning_lines(self) -> list[str]:
        out = []
        for w in self.warnings:
            line = self.lines.get(w.field)
            out.append(f"{self.path}:{line}: warning: {w.rule}: {w.message}" if line else f"{self.path}: warning: {w.rule}: {w.message}")
        return out

    def as_dict(self) -> dict:
        return {
            "file": self.path,
            "status": self.status,
            "errors": self.errors,
            "rules": [
                {"rule": r.rule, "passed": r.passed, "message": r.message, "line": self.lines.get(r.field), "worst": r.worst}
                for r in self.rules
            ],
            "warnings": [{"rule": w.rule, "message": w.message, "line": self.lines.get(w.field)} for w in self.warnings],
        }


def check_design_file(path) -> FileCheck:
    from ..specs.loading import load_design, measurement_files, read_toml
    from ..specs.toml_lines import index_lines, line_of

    try:
        design = load_design(path)
    except SpecError as exc:
        return FileCheck(str(path), "invalid", errors=exc.lines())
    _, text = read_toml(path)
    index = index_lines(text)
    missing = [(i, f) for i, f in enumerate(measurement_files(design, path)) if not f.is_file()]
    if missing:
        return FileCheck(str(path), "invalid", errors=[
            f"{path}:{line_of(index, ('measurements', i)) or line_of(index, ('measurements',))}: measurements[{i}]: "
            f"{design.measurements[i]!r} names no file (looked for {f})" for i, f in missing])
    rules, warnings = all_rules(design), design_warnings(design)
    lines = {r.field: line_of(index, r.field) for r in rules + warnings}
    status = "pass" if all(r.passed for r in rules) else "fail"
    return FileCheck(str(path), status, rules, lines=lines, warnings=warnings)
