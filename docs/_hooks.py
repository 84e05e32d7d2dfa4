"""Build hooks of the documentation site (named in `mkdocs.yml`).

- The notebooks of `notebooks/` join the site as `notebooks/*.ipynb`, where
  mkdocs-jupyter renders them from their stored outputs (never executed). They
  stay in `notebooks/`, where the test command runs them.
- `report.md` is one run of `frictionjax reproduce` and links every figure that
  run wrote; only some of them are kept in `docs/`. A link to a figure that is
  not kept becomes plain text saying where it comes from, so the strict build
  checks every other link.
"""

import re
from pathlib import Path

import mkdocs.plugins
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
REPORT = "report.md"
_FIGURE_LINK = re.compile(r"\[(?P<text>[^\]]+)\]\((?P<target>[^)\s]+\.png)\)")


# Before mkdocs-jupyter, which picks the notebooks out of the file list.
@mkdocs.plugins.event_priority(100)
def on_files(files, config):
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        # A file of the repository root's tree, not a generated one:
        # mkdocs-jupyter reads the notebook from `src_dir`.
        files.append(
            File(
                f"notebooks/{path.name}",
                src_dir=str(ROOT),
                dest_dir=config["site_dir"],
                use_directory_urls=config["use_directory_urls"],
            )
        )
    return files


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri != REPORT:
        return markdown

    def link(match):
        if files.get_file_from_path(match["target"]) is not None:
            return match[0]
        return f"{match['text']} (`{match['target']}`, written by the run)"

    return _FIGURE_LINK.sub(link, markdown)
