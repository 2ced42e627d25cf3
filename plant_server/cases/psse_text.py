"""PSS/E text files (raw and dyr) share one lexical rule: a '/' outside quotes ends a record's
data; what follows it is a comment."""
from __future__ import annotations


def split_slash(s: str) -> tuple[str, bool, str]:
    """(text before the first '/' outside quotes, whether there was one, the rest)."""
    q = None
    for i, ch in enumerate(s):
        if q:
            if ch == q:
                q = None
        elif ch in "'\"":
            q = ch
        elif ch == "/":
            return s[:i], True, s[i + 1:]
    return s, False, ""
