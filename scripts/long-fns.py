#!/usr/bin/env python3
"""Functions in src/ longer than N lines (from the `fn` line to its closing brace), test modules aside."""
import os, re, sys
N = int(sys.argv[1]) if len(sys.argv) > 1 else 80
root = sys.argv[2] if len(sys.argv) > 2 else "src"
FN = re.compile(r'^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern\s+"C"\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)')
STR = re.compile(r'"(\\.|[^"\\])*"|\'(\\.|[^\'\\])\'')
def code(l):
    l = STR.sub('""', l)
    i = l.find("//")
    return l if i < 0 else l[:i]
out = []
for d, _, fs in os.walk(root):
    for f in sorted(fs):
        if not f.endswith(".rs"): continue
        p = os.path.join(d, f)
        lines = open(p).read().split("\n")
        i = 0
        while i < len(lines):
            if lines[i].strip() == "#[cfg(test)]":
                # skip item
                depth, opened = 0, False
                while i < len(lines):
                    for ch in code(lines[i]):
                        if ch == '{': depth += 1; opened = True
                        elif ch == '}': depth -= 1
                    i += 1
                    if opened and depth == 0: break
                continue
            m = FN.match(lines[i])
            if m:
                depth, opened, j = 0, False, i
                while j < len(lines):
                    c = code(lines[j])
                    if not opened and c.rstrip().endswith(';') and '{' not in c: break
                    for ch in c:
                        if ch == '{': depth += 1; opened = True
                        elif ch == '}': depth -= 1
                    if opened and depth <= 0: break
                    j += 1
                n = j - i + 1
                if opened and n > N:
                    out.append((n, p, i + 1, m.group(7)))
            i += 1
for n, p, l, name in sorted(out, key=lambda t: (t[1], t[2])):
    print(f"{n:4d} {p}:{l} {name}")
print(len(out), "functions over", N, file=sys.stderr)
