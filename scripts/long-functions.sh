#!/usr/bin/env bash
# Lists the functions longer than a limit (default 80 lines, from the line that opens the body to
# the one that closes it), longest first, in the project's sources outside tests, vendored code and
# generated files: `scripts/long-functions.sh [LIMIT] [DIR...]` (DIRs default to the project's
# code rooms). Exits 0 whatever it finds: it is a list to work from, not a gate.
#
# A heuristic, not a parser: a definition is a line with a "(" that is not a preprocessor line, a
# comment, a namespace, a type, a statement (if, for, return, ...), an initialisation ("=") or a
# call taking a lambda ("["), whose signature ends with "{" before any ";"; its body ends at the
# next "}" at the same indentation. Functions inside a function (a local class's) are counted
# within it. Files whose first lines say "generated" are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
limit=80
if [[ $# -gt 0 && $1 =~ ^[0-9]+$ ]]; then limit=$1; shift; fi
dirs=("$@")
[[ ${#dirs[@]} -gt 0 ]] || dirs=(core io vision drivers daemon sim bench fuzz)
find "${dirs[@]}" -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.h' -o -name '*.cc' \) 2>/dev/null | sort |
  python3 -c '
import re, sys
limit = int(sys.argv[1])
skip = re.compile(r"^\s*(#|//|/\*|\*|namespace\b|extern\b|(struct|class|enum|union)\b[^(]*$|}|using\b|static_assert\b|"
                  r"(if|for|while|switch|catch|else|do|return|try|case|default)\b|$)")
found = []
for path in (l.strip() for l in sys.stdin):
    try:
        lines = open(path, encoding="utf-8", errors="replace").read().split("\n")
    except OSError:
        continue
    if any("generated" in l.lower() for l in lines[:5]):
        continue
    i = 0
    while i < len(lines):
        line = lines[i]
        indent = len(line) - len(line.lstrip())
        if skip.match(line) or "(" not in line or line.rstrip().endswith(";"):
            i += 1
            continue
        # The signature: up to the "{" that opens the body, unless a ";" ends it first.
        j, sig, opens = i, "", False
        while j < len(lines) and j < i + 12:
            code = lines[j].split("//")[0].rstrip()
            sig += code + " "
            if "{" in code:
                opens = code.endswith("{") and code.count("{") == code.count("}") + 1
                break
            if ";" in code:
                break
            j += 1
        head = sig.split("(")[0]
        if not opens or "=" in head or "[" in sig.split("{")[0] or "return" in head:
            i = j + 1 if j > i and not opens else i + 1
            continue
        close = " " * indent + "}"
        k = j + 1
        while k < len(lines) and not (lines[k].startswith(close) and len(lines[k]) - len(lines[k].lstrip()) == indent):
            k += 1
        length = k - i + 1
        if length > limit and k < len(lines):
            name = re.sub(r"\s+", " ", head).strip().split(" ")[-1]
            found.append((length, path, i + 1, name))
        i = k + 1 if indent == 0 else j + 1
for length, path, line, name in sorted(found, key=lambda f: (-f[0], f[1], f[2])):
    print(f"{length:5d}  {path}:{line}  {name}")
' "$limit"
