"""Tables and figures from an existing store, without recomputing any run.

``pipeline report OUTPUT_FOLDER`` (or ``python -m pipeline.report``) rebuilds ``tables/`` and ``figures/``
there.
"""

import argparse
import sys
from pathlib import Path

from pipeline.plots import build_figures
from pipeline.results import check_store, open_results
from pipeline.store import StoreError
from pipeline.tables import build_tables, write_table

NOTES = {
    "noise_crb": "Spread (std, ddof=1) of the estimates across seeds against the Cramer-Rao bound"
    " sqrt(sigma^2 [(S^T S)^-1]_jj) at the reference, sigma = NSR/100 std(clean); robust_*: 1.4826 MAD.",
    "de_settings": "Success: best MSE below 1e-6 % after 200 generations; evaluations to target ="
    " population size x (first generation below target + 1).",
    "ranges": "DE settings of this study: see the store's config attrs (the ranges sweep uses de=paper,"
    " F 0.9 / CR 0.5, unless de was set on the command line). Paper values in *_paper columns.",
    "noise": "MSE noisy: eq. 8 against the noisy reference, normalised by its variance; floor ="
    " 100 r^2/(1+r^2). Paper values (Table 4) in *_paper columns.",
}


def build_reports(output_dir: Path, *, print_tables: bool = False) -> dict[str, Path]:
    """Write every table (Markdown, CSV) and figure (PNG) the store in ``output_dir`` supports."""
    output_dir = Path(output_dir)
    ds = open_results(output_dir)
    written = {}
    for name, table in build_tables(ds).items():
        note = next((v for k, v in NOTES.items() if name.startswith(k)), "")
        md = write_table(table, output_dir / "tables", name, note)
        written[name] = output_dir / "tables" / f"{name}.md"
        if print_tables:
            print(md)
    for path in build_figures(ds, output_dir / "figures"):
        written[path.stem] = path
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
