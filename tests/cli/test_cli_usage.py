"""`diffvla` usage and version: each command's usage (`<command> --help`, `-h`, `help <command>`)
lists every option the command accepts and no other (each listed option is accepted; every other
option named anywhere in the usage texts is refused as unknown), every option the tool's source
reads is listed, and --version names the build.

Usage: test_cli_usage.py DIFFVLA SOURCE_DIR
"""
import os
import re
import subprocess
import sys

DIFFVLA, SOURCE = sys.argv[1:3]
failures = []
COMMANDS = ["inspect", "plan", "run", "gen", "cpu"]


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def diffvla(*args):
    return subprocess.run([DIFFVLA, *args], capture_output=True, text=True, timeout=120)


def listed(usage):
    """The options of a usage text: {name: takes a value}."""
    out = {}
    for m in re.finditer(r"^  --([a-z0-9-]+)( [A-Z][A-Za-z0-9.]*)?  ", usage, re.M):
        out[m.group(1)] = m.group(2) is not None
    return out


usages = {}
for cmd in COMMANDS:
    p = diffvla(cmd, "--help")
    check(p.returncode == 0 and p.stdout.startswith("usage: diffvla " + cmd),
          f"{cmd} --help: exit {p.returncode}, {p.stdout[:80]!r}")
    for other in ([cmd, "-h"], ["help", cmd]):
        q = diffvla(*other)
        check(q.returncode == 0 and q.stdout == p.stdout, f"{' '.join(other)} prints the same usage")
    usages[cmd] = listed(p.stdout)

p = diffvla("--help")
check(p.returncode == 0 and all(f"  {c}" in p.stdout for c in COMMANDS), "--help lists the commands")
check(diffvla().returncode == 2, "no command: exit 2")
p = diffvla("help", "nosuch")
check(p.returncode == 2 and "nosuch" in p.stderr, "help of an unknown command: exit 2, named")
check(usages["run"].get("no-verify") is False, "run lists --no-verify")
check(usages["plan"].get("json") is False and usages["run"].get("json") is True,
      "plan --json is a flag, run --json takes a file")
check(usages["cpu"] == {}, "cpu takes no option")

# The parser accepts exactly what the usage lists.
every = set().union(*(set(u) for u in usages.values()))
for cmd in COMMANDS:
    for name in sorted(every):
        args = [cmd, "--" + name] + (["x"] if usages[cmd].get(name) else [])
        p = diffvla(*args)
        unknown = f"unknown option --{name}" in p.stderr
        if name in usages[cmd]:
            check(not unknown, f"{' '.join(args)}: listed but refused: {p.stderr.strip()[:120]}")
        else:
            check(unknown and p.returncode == 2, f"{' '.join(args)}: not listed but accepted")
# A usage error shows the usage of the command it is about.
p = diffvla("gen", "--nosuch")
check(p.returncode == 2 and "usage: diffvla gen" in p.stderr, "a usage error prints the command's usage")

# Every option the tool's source reads (a.has / a.get / a.get_int / option_ms) is listed.
read = set()
for f in ["runtime/cli/diffvla.cpp", "runtime/cli/options.cpp"]:
    text = open(os.path.join(SOURCE, f)).read()
    read |= set(re.findall(r'\b(?:has|get|get_int)\("([a-z0-9-]+)"', text))
    read |= set(re.findall(r'option_ms\(a, "([a-z0-9-]+)"', text))
    for group in re.findall(r"for \(const char\* \w+ : \{([^}]*)\}\)", text):
        read |= set(re.findall(r'"([a-z0-9-]+)"', group))
check(len(read) > 20, f"the source scan finds the options read ({len(read)})")
for name in sorted(read - every):
    check(False, f"--{name} is read by the tool but listed in no usage")

p = diffvla("--version")
v = p.stdout
check(p.returncode == 0 and v.startswith("diffvla "), "--version: first line")
for key in ["revision", "compiler", "flags", "levels", "model format version", "pictures"]:
    check(re.search(r"^" + key, v, re.M) is not None, f"--version names {key}: {v[:300]!r}")
check("scalar" in v, "--version lists the scalar level")
check("-ffp-contract=off" in v, "--version shows the build flags")

if failures:
    print(f"{len(failures)} check(s) failed")
    sys.exit(1)
print("all checks passed")
