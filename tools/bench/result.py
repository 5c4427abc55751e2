"""One benchmark's result: a titled table with notes, and its plain-text rendering."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class BenchResult:
    """Rows of one benchmark: a title, column names, rows and notes (goals, verdicts)."""

    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def render(self) -> str:
        """The result as a plain-text table."""
        widths = [len(c) for c in self.columns]
        for row in self.rows:
            widths = [max(w, len(v)) for w, v in zip(widths, row, strict=True)]
        lines = [f"== {self.title}"]
        lines.append("  ".join(c.ljust(w) for c, w in zip(self.columns, widths, strict=True)))
        for row in self.rows:
            lines.append("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))
        lines.extend(f"   {n}" for n in self.notes)
        return "\n".join(lines)
