"""The shape the code keeps so that a reader can hold each part in their head: no source
file in src/ over 500 lines, no C++ function over 60 lines (the C++ sources put a
function's braces alone at column 0, which is what is counted here)."""
import glob
import os

from conftest import REPO

MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 60


def sources(*patterns):
    for pattern in patterns:
        yield from sorted(glob.glob(os.path.join(REPO, "src", "**", pattern), recursive=True))


def functions(path):
    """(first line, length, signature) of each function defined at namespace level."""
    lines = open(path).read().split("\n")
    start = None
    for i, line in enumerate(lines):
        if line == "{":
            before = lines[i - 1].strip() if i else ""
            if start is None and not before.startswith(("namespace", "class ", "struct ", "enum ")):
                start = i
        elif line.startswith("}") and start is not None:
            signature = lines[start - 1].strip()
            yield start, i - start + 1, signature
            start = None


def test_no_source_file_over_500_lines():
    long = {os.path.relpath(p, REPO): n for p in sources("*.cpp", "*.h", "*.py")
            if (n := sum(1 for _ in open(p))) > MAX_FILE_LINES}
    assert not long, "files over %d lines: %s" % (MAX_FILE_LINES, long)


def test_no_function_over_60_lines():
    long = ["%s:%d %s (%d lines)" % (os.path.relpath(p, REPO), line + 1, sig, n)
            for p in sources("*.cpp") for line, n, sig in functions(p) if n > MAX_FUNCTION_LINES]
    assert not long, "functions over %d lines:\n" % MAX_FUNCTION_LINES + "\n".join(long)


def test_the_counter_sees_functions():
    # The counter must find the pipeline's functions, or the test above checks nothing.
    found = list(functions(os.path.join(REPO, "src", "core", "pipeline", "pipeline.cpp")))
    assert len(found) >= 15 and all(n >= 3 for _, n, _ in found)
