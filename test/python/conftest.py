import os
import sys

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
# Behind the devel space's package (which also carries the generated messages), so that
# the tests still run from a plain checkout for the parts that need no messages.
sys.path.append(os.path.join(REPO, "src"))
