#!/usr/bin/env python3
"""Checks the include graph of the production folders against docs/architecture.md.

Every `#include "folder/..."` in a production folder must name the folder itself or one the
table lets it use; planner/, slicer/ and motion/ must not touch files. Prints
`file:line: what is wrong` for each break and exits 1; exits 0 when every arrow points down.
The table below and the one in docs/architecture.md list the same rows in the same order, and
the script checks that too.

Usage: check_layers.py [SOURCE_DIR]  (default: the repository this script is in)
       check_layers.py --self-test [SOURCE_DIR]  (the check finds breaks planted in a small tree)
"""

import pathlib
import re
import sys

# Lowest first. A folder may include itself and the folders listed after it here.
LAYERS = [
    ("motion", []),
    ("io", []),
    ("machine_profiles", ["io", "motion"]),
    ("gcode", []),
    ("jobs", ["machine_profiles", "io", "motion"]),
    ("slicer", ["jobs", "io", "motion"]),
    ("planner", ["jobs", "machine_profiles", "io", "motion"]),
    ("hal", []),
    ("drivers", ["hal", "gcode", "machine_profiles", "io", "motion"]),
    ("sim", ["hal", "gcode", "machine_profiles", "io", "motion"]),
    ("host", ["planner", "slicer", "jobs", "drivers", "hal", "gcode", "machine_profiles", "io",
              "motion"]),
    ("tools", ["host", "sim", "planner", "slicer", "jobs", "drivers", "hal", "gcode",
               "machine_profiles", "io", "motion"]),
]

# Temporary: `serve --simulate` and `trunnion sim` build their simulated boards inside host/.
# To go once the daemon takes its board through the link contract from tools/.
EXCEPTIONS = {
    ("host/board_link.cpp", "sim"),
    ("host/simulated_rig.hpp", "sim"),
}

# Folders that do no file I/O: they are handed text and values, never paths to open.
NO_FILE_IO = ["motion", "slicer", "planner"]
FILE_IO_INCLUDES = {"fstream", "cstdio", "stdio.h", "fcntl.h", "unistd.h", "io/text_file.hpp"}
FILE_IO_CALLS = re.compile(
    r"\b(ifstream|ofstream|fstream|fopen|directory_iterator|recursive_directory_iterator|"
    r"is_regular_file|is_directory|read_text_file)\b|(?<![\w>])::open\s*\(|filesystem::exists\b")

INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^">]+)[">]')


def code_of(line):
    """The line without its // comment and string literals (a rough cut, enough for C++ here)."""
    line = re.sub(r'"(\\.|[^"\\])*"', '""', line)
    return line.split("//", 1)[0]


def check_doc(doc):
    """The doc's table rows, folder and `may include`, in the same order as LAYERS."""
    rows = []
    for number, line in enumerate(doc.read_text().splitlines(), 1):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and re.fullmatch(r"`[a-z_]+/`", cells[0]):
            folder = cells[0].strip("`/")
            uses = [u.strip("`/ ") for u in cells[-1].split(",") if u.strip("`/ —-")]
            rows.append((number, folder, uses))
    problems = []
    expected = [(folder, uses) for folder, uses in LAYERS]
    found = [(folder, uses) for _, folder, uses in rows]
    if list(reversed(found)) != expected:
        problems.append(f"{doc}:1: the layer table (top to bottom) is not scripts/check_layers.py's"
                        f" LAYERS (lowest first): doc has {list(reversed(found))}, script has"
                        f" {expected}")
    return problems


def check(root, doc):
    """Every break of the rules in the production folders under `root`, as file:line: text."""
    allowed = {folder: set(uses) | {folder} for folder, uses in LAYERS}
    folders = set(allowed)
    problems = check_doc(doc)
    files = 0
    for folder, _ in LAYERS:
        for path in sorted((root / folder).rglob("*")):
            if path.suffix not in (".cpp", ".hpp", ".h"):
                continue
            files += 1
            name = path.relative_to(root).as_posix()
            for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
                where = f"{name}:{number}"
                match = INCLUDE.match(line)
                if match:
                    header = match.group(2)
                    target = header.split("/", 1)[0]
                    if match.group(1) == '"' and "/" in header and target in folders:
                        if target not in allowed[folder] and (name, target) not in EXCEPTIONS:
                            problems.append(f"{where}: {folder}/ includes {header}; {folder}/ may"
                                            f" use only {', '.join(sorted(allowed[folder]))}")
                    if folder in NO_FILE_IO and header in FILE_IO_INCLUDES:
                        problems.append(f"{where}: {folder}/ does no file I/O, but includes"
                                        f" <{header}>")
                    continue
                if folder in NO_FILE_IO:
                    call = FILE_IO_CALLS.search(code_of(line))
                    if call:
                        problems.append(f"{where}: {folder}/ does no file I/O, but uses"
                                        f" {call.group(0).strip()}")
    return files, problems


def self_test(doc):
    """The check on a small tree with one break of each kind finds exactly those."""
    import tempfile
    tree = {
        "planner/plan.cpp": '#include "planner/plan.hpp"\n#include "hal/clock.hpp"\n'
                            '#include <fstream>\n// std::ifstream in a comment is fine\n'
                            'auto job = WaypointJob::open(path);\nstd::ifstream in(path);\n',
        "drivers/link.cpp": '#include "hal/clock.hpp"\n#include "sim/line_board.hpp"\n',
        "host/board_link.cpp": '#include "sim/line_board.hpp"\n',
        "host/api.cpp": '#include "sim/line_board.hpp"\n#include "tools/x.hpp"\n',
        "slicer/mesh.cpp": 'int fd = ::open("m.tet", 0);\n',
    }
    expected = [
        "drivers/link.cpp:2: drivers/ includes sim/line_board.hpp",
        "host/api.cpp:1: host/ includes sim/line_board.hpp",
        "host/api.cpp:2: host/ includes tools/x.hpp",
        "planner/plan.cpp:2: planner/ includes hal/clock.hpp",
        "planner/plan.cpp:3: planner/ does no file I/O, but includes <fstream>",
        "planner/plan.cpp:6: planner/ does no file I/O, but uses ifstream",
        "slicer/mesh.cpp:1: slicer/ does no file I/O, but uses ::open(",
    ]
    with tempfile.TemporaryDirectory() as directory:
        root = pathlib.Path(directory)
        for name, text in tree.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_text(text)
        _, problems = check(root, doc)
    found = sorted(p.split(";")[0] for p in problems)
    if found != expected:
        print("check_layers self-test: expected", *expected, "found", *found, sep="\n  ")
        return 1
    print(f"check_layers self-test: {len(expected)} breaks found, as planted")
    return 0


def main():
    arguments = [a for a in sys.argv[1:] if not a.startswith("--")]
    root = pathlib.Path(arguments[0] if arguments else pathlib.Path(__file__).parent.parent)
    doc = root / "docs" / "architecture.md"
    if "--self-test" in sys.argv:
        return self_test(doc)
    files, problems = check(root, doc)
    for problem in problems:
        print(problem)
    print(f"check_layers: {files} files, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
