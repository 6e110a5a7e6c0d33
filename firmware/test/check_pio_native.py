#!/usr/bin/env python3
"""Offline stand-in for ``pio test -e native`` (``make check-pio-native``).

PlatformIO cannot build here (it downloads the native platform and GoogleTest first), so this
script compiles what that env would compile, from the same configuration: every C/C++ file placed
directly in ``test_dir`` (PlatformIO's ``+<*.cpp>`` test filter is not recursive), the sources of
each library under ``lib_dir`` that the tests include, the env's ``build_flags`` and each
library's ``library.json`` ``build.flags`` (relative to the library, as PlatformIO applies them),
plus the macros PlatformIO defines for a test build. It links GoogleTest *without* gtest_main, as
PlatformIO's googletest runner does, and runs the result. A wrong ``test_dir``, a missing
``main()``, a lost include path or vector-file define in ``platformio.ini`` fails here.

With ``--pio PATH`` it also runs ``pio project config`` on the file.
"""

from __future__ import annotations

import argparse
import configparser
import json
import os
import re
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SRC_EXT = (".c", ".cc", ".cpp", ".S")
INCLUDE_RE = re.compile(r'^\s*#\s*include\s*[<"]([^>"]+)[>"]', re.MULTILINE)


def fail(msg: str) -> None:
    print(f"check-pio-native: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def load_config(ini: Path) -> configparser.ConfigParser:
    cfg = configparser.ConfigParser(interpolation=None, comment_prefixes=(";", "#"),
                                    inline_comment_prefixes=None)
    cfg.read(ini, encoding="utf-8")
    return cfg


def option(cfg: configparser.ConfigParser, env: str, key: str) -> str | None:
    """An env option, falling back to the common [env] section, as PlatformIO does."""
    for section in (f"env:{env}", "env"):
        if cfg.has_option(section, key):
            return cfg.get(section, key)
    return None


def expand(flag: str, variables: dict[str, str]) -> str:
    def sub(m: re.Match) -> str:
        name = m.group(1) or m.group(2)
        if name not in variables:
            fail(f"build flag {flag!r} uses ${name}, which this check does not know")
        return variables[name]

    return re.sub(r"\$\{(\w+)\}|\$(\w+)", sub, flag)


def split_flags(text: str, variables: dict[str, str]) -> list[str]:
    out = []
    for line in text.splitlines():
        out += [expand(tok, variables) for tok in shlex.split(line)]
    return out


def absolute_includes(flags: list[str], base: Path) -> list[str]:
    """-I paths relative to ``base`` made absolute (PlatformIO resolves them that way)."""
    out = []
    for f in flags:
        if f.startswith("-I") and not os.path.isabs(f[2:]):
            f = "-I" + str((base / f[2:]).resolve())
        out.append(f)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ini", type=Path, default=ROOT / "platformio.ini")
    ap.add_argument("--env", default="native")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "pio-native")
    ap.add_argument("--cxx", default=os.environ.get("CXX", "g++"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--pio", help="pio executable: also run `pio project config`")
    args = ap.parse_args()

    project = args.ini.resolve().parent
    cfg = load_config(args.ini)
    if not cfg.has_section(f"env:{args.env}"):
        fail(f"{args.ini.name} has no [env:{args.env}]")
    if option(cfg, args.env, "test_framework") != "googletest":
        fail(f"[env:{args.env}] does not use test_framework = googletest")

    def project_dir(key: str, default: str) -> Path:
        value = cfg.get("platformio", key, fallback=default)
        return (project / value).resolve()

    test_dir = project_dir("test_dir", "test")
    lib_dir = project_dir("lib_dir", "lib")
    include_dir = project_dir("include_dir", "include")
    variables = {
        "PROJECT_DIR": str(project),
        "PROJECT_TEST_DIR": str(test_dir),
        "PROJECT_LIB_DIR": str(lib_dir),
        "PROJECT_INCLUDE_DIR": str(include_dir),
        "PROJECT_SRC_DIR": str(project_dir("src_dir", "src")),
        "PIOENV": args.env,
    }
    if not test_dir.is_dir():
        fail(f"test_dir {test_dir} does not exist")

    # PlatformIO makes a test application of a folder named test_*; only when there is none do
    # the files directly in test_dir form the single test application ("*").
    suites = [p for p in test_dir.rglob("test_*") if p.is_dir()]
    if suites:
        fail(f"test_dir has test_* folders ({suites[0]}): the files in {test_dir} would not be built")
    tests = sorted(p for p in test_dir.iterdir() if p.is_file() and p.suffix in SRC_EXT)
    if not tests:
        fail(f"no test sources directly in {test_dir}")

    # Libraries under lib_dir whose headers the tests include (what the LDF would pick up; its
    # deep+ mode follows includes further, which the libraries here do not need).
    included = set()
    for t in list(test_dir.iterdir()):
        if t.is_file():
            included |= set(INCLUDE_RE.findall(t.read_text(errors="replace")))
    libs = []
    for lib in sorted(p for p in lib_dir.iterdir() if p.is_dir()):
        headers = {h.name for h in lib.rglob("*.h")}
        if headers & included:
            libs.append(lib)
    if not libs:
        fail(f"the tests include no header of a library under {lib_dir}")

    env_flags = split_flags(option(cfg, args.env, "build_flags") or "", variables)
    env_flags = absolute_includes(env_flags, project)
    pio_macros = ["-DPLATFORMIO=60200", "-DPIO_UNIT_TESTING", "-DUNIT_TEST"]

    lib_sources: list[tuple[Path, list[str]]] = []
    lib_includes: list[str] = []
    for lib in libs:
        manifest = lib / "library.json"
        lib_flags: list[str] = []
        if manifest.exists():
            build = json.loads(manifest.read_text()).get("build", {})
            raw = build.get("flags", [])
            raw = [raw] if isinstance(raw, str) else raw
            for item in raw:
                lib_flags += absolute_includes(split_flags(item, variables), lib)
        src = lib / "src" if (lib / "src").is_dir() else lib
        # A library exports its own folder and the include paths its flags add to its users.
        lib_includes += [f"-I{src}"] + [f for f in lib_flags if f.startswith("-I")]
        for s in sorted(src.rglob("*")):
            if s.suffix in SRC_EXT and not {"test", "tests", "examples", "example"} & set(
                s.relative_to(lib).parts
            ):
                lib_sources.append((s, lib_flags + [f"-I{src}"]))

    # Test files see test_dir and every used library; a library sees itself and its own flags.
    jobs = [(t, [f"-I{test_dir}"] + lib_includes) for t in tests] + lib_sources
    args.out.mkdir(parents=True, exist_ok=True)

    def compile_one(job: tuple[Path, list[str]]) -> tuple[Path, Path, str]:
        src, extra = job
        obj = args.out / (src.relative_to(project).as_posix().replace("/", "__") + ".o")
        cmd = [args.cxx, "-c", "-O0", *env_flags, *pio_macros, *extra, str(src), "-o", str(obj)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        return src, obj, (res.stderr if res.returncode else "")

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(compile_one, jobs))
    errors = [(s, e) for s, _, e in results if e]
    for s, e in errors:
        print(e, file=sys.stderr)
    if errors:
        fail(f"{len(errors)} file(s) did not compile, first {errors[0][0].relative_to(project)}")

    exe = args.out / "program"
    link = [args.cxx, *[str(o) for _, o, _ in results], "-o", str(exe), "-lgtest", "-lpthread"]
    res = subprocess.run(link, capture_output=True, text=True)
    if res.returncode:
        print(res.stderr, file=sys.stderr)
        fail("link failed (without gtest_main the tests must define main() under PIO_UNIT_TESTING)")

    res = subprocess.run([str(exe), "--gtest_brief=1"], capture_output=True, text=True)
    summary = [ln for ln in res.stdout.splitlines() if ln.startswith("[  PASSED  ]")
               or ln.startswith("[  FAILED  ]") or "tests ran" in ln]
    if res.returncode or not any(ln.startswith("[  PASSED  ]") for ln in summary):
        print(res.stdout[-4000:], res.stderr[-2000:], file=sys.stderr)
        fail("the test program did not pass")

    if args.pio:
        res = subprocess.run([args.pio, "project", "config", "-d", str(project)],
                             capture_output=True, text=True)
        if res.returncode:
            print(res.stdout, res.stderr, file=sys.stderr)
            fail("`pio project config` rejects the file")
        print("check-pio-native: `pio project config` accepts", args.ini.name)

    rel = [t.relative_to(project).as_posix() for t in tests]
    print(f"check-pio-native: [env:{args.env}] test application '*' = {len(rel)} files in "
          f"{test_dir.relative_to(project)} + {', '.join(l.name for l in libs)} "
          f"({len(lib_sources)} sources); {' '.join(summary)}")


if __name__ == "__main__":
    main()
