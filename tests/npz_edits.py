"""A demo file with some of its arrays changed, for the tests of what bad files get."""
import numpy as np


def rewrite(src, dst, **changes):
    """Copy the .npz at src to dst with each named array replaced: by changes[k](array) when callable,
    else by the value given; None deletes the array."""
    with np.load(src, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    for k, v in changes.items():
        if v is None:
            del data[k]
        else:
            data[k] = v(data[k]) if callable(v) else v
    np.savez(dst, **data)
    return str(dst)
