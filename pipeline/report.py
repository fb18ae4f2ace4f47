"""Tables and figures from an existing store, without recomputing any run.

``pipeline report OUTPUT_FOLDER`` (or ``python -m pipeline.report``) rebuilds ``tables/`` and ``figures/``
there.
"""

import argparse
import sys
from pathlib import Path

import xarray as xr

from pipeline.plots import build_figures
from pipeline.results import check_store, open_results
from pipeline.store import StoreError
from pipeline.tables import build_tables, summarize, terminal_view, write_table


def write_tables(
    ds: xr.Dataset, output_dir: Path, *, print_tables: bool = False, summary: xr.Dataset | None = None
) -> dict[str, Path]:
    """Write every table the store ``ds`` supports into ``output_dir/tables`` (full Markdown and CSV)
    and, with ``print_tables``, print each one's compact terminal view."""
    written = {}
    for name, table in build_tables(ds, summary=summary).items():
        write_table(table, Path(output_dir) / "tables", name)
        written[name] = Path(output_dir) / "tables" / f"{name}.md"
        if print_tables:
            print(terminal_view(table, name), flush=True)
    return written


def write_figures(ds: xr.Dataset, output_dir: Path, *, summary: xr.Dataset | None = None) -> dict[str, Path]:
    """Write every figure the store ``ds`` supports into ``output_dir/figures`` (PNG)."""
    return {p.stem: p for p in build_figures(ds, Path(output_dir) / "figures", summary=summary)}


def build_reports(
    output_dir: Path, *, print_tables: bool = False, tables: bool = True, figures: bool = True
) -> dict[str, Path]:
    """Write the tables (Markdown, CSV), then the figures (PNG), that the store in ``output_dir``
    supports; ``tables=False`` or ``figures=False`` skips either (e.g. tables printed first, figures
    after the timing line: :func:`write_tables` and :func:`write_figures` on one opened store)."""
    ds = open_results(output_dir)
    summary = summarize(ds)
    written = write_tables(ds, output_dir, print_tables=print_tables, summary=summary) if tables else {}
    if figures:
        written.update(write_figures(ds, output_dir, summary=summary))
    return written


def main(argv: list[str] | None = None, prog: str = "python -m pipeline.report") -> int:
    """``pipeline report DIR [--quiet]`` (or ``python -m pipeline.report``)."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Rebuild the tables and figures of an output folder from its store."
    )
    parser.add_argument("output_dir", type=Path, help="an output folder holding results.zarr")
    parser.add_argument("--quiet", action="store_true", help="do not print the tables")
    args = parser.parse_args(argv)
    try:
        check_store(args.output_dir)
        written = build_reports(args.output_dir, print_tables=not args.quiet)
    except (FileNotFoundError, StoreError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} tables and figures under {args.output_dir.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
