"""Every key path of a parsed document (JSON or TOML): what the fuzz tests pick a field to change from."""


def key_paths(obj, prefix=(), items=None):
    """The key paths of ``obj``: tables or objects, array items (the first ``items`` of each array,
    or all) and leaves, each a tuple of keys and indexes; the root itself is not one."""
    if prefix:
        yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from key_paths(v, (*prefix, k), items)
    elif isinstance(obj, list):
        for i, v in enumerate(obj if items is None else obj[:items]):
            yield from key_paths(v, (*prefix, i), items)
