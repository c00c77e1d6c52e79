"""The one error type the CLI turns into a one-line message instead of a traceback."""


class DbhlError(ValueError):
    """Bad input from a user: an unknown name, a value out of range, a wrong shape."""


def check_choice(param: str, value: str, allowed: "list[str] | tuple[str, ...]") -> str:
    """Return `value` if it is one of `allowed`, else raise a DbhlError naming both."""
    if value not in allowed:
        raise DbhlError(f"unknown {param} {value!r}; allowed: {', '.join(allowed)}")
    return value


def check_range(param: str, value: float, low: float, high: float, *,
                low_open: bool = False) -> float:
    """Return `value` if low (<|<=) value <= high, else raise a DbhlError naming the bounds."""
    ok = (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise DbhlError(f"{param}={value} is out of range; allowed: {bracket}{low}, {high}]")
    return float(value)
