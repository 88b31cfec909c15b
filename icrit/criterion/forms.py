"""The names of the three forms of the criterion.

The forms are numbered as in the literature, (1), (3) and (5); case files name them:

==================== ====== ===========================================================
name                 number what is averaged over the incubation time τ
==================== ====== ===========================================================
``"space-time"``     (1)    the stress averaged over d ahead of a crack tip
``"stress-intensity"`` (3)  the stress-intensity factor K_I at the tip
``"element"``        (5)    an element's normal stresses (cells of size d)
==================== ====== ===========================================================

A case may still give the number (``form = 1`` or ``form = "1"``): it means the same.
A run records the number (``events/form`` of the results file holds ``"1"``, ``"3"``,
``"5"``, as it always has), so that files old and new read alike; :func:`form_name` gives
the name of a recorded form.

Examples
--------
>>> form_number("space-time"), form_number(3), form_number("5")
('1', '3', '5')
>>> form_name("3")
'stress-intensity'
>>> form_number("K", allowed=("1", "3"))
Traceback (most recent call last):
...
icrit.errors.UnknownNameError: ...
"""

from __future__ import annotations

from icrit.errors import UnknownNameError

__all__ = ["FORM_NAMES", "form_number", "form_name"]

#: The name of each form, by its number.
FORM_NAMES = {"1": "space-time", "3": "stress-intensity", "5": "element"}

_NUMBER_OF = {name: number for number, name in FORM_NAMES.items()}


def form_number(form, field: str = "criterion.form", allowed=tuple(FORM_NAMES)) -> str:
    """The number (``"1"``, ``"3"`` or ``"5"``) of a form given by name or by number.

    Parameters
    ----------
    form : str or int
        ``"space-time"``, ``"stress-intensity"``, ``"element"``, or the number as an integer
        or a string.
    field : str
        The field named by the error.
    allowed : sequence of str
        The numbers of the forms accepted here (e.g. ``("1", "3")`` at a crack tip).

    Raises
    ------
    UnknownNameError
        For any other value, listing the accepted names (and their numbers).
    """
    key = str(form).strip() if isinstance(form, (str, int)) and not isinstance(form, bool) else None
    number = None if key is None else _NUMBER_OF.get(key, key)
    if number is None or number not in allowed:
        valid = [f"{FORM_NAMES[n]} ({n})" for n in allowed]
        raise UnknownNameError(field, form, valid)
    return number


def form_name(number) -> str:
    """The name of a form given by its number (or by its name); ``""`` (no form) stays ``""``.

    Other recorded forms (e.g. ``"contact"``, ``"path"`` of events that are no criterion) are
    returned as they are.

    >>> form_name(5), form_name("space-time"), form_name("contact")
    ('element', 'space-time', 'contact')
    """
    key = str(number).strip()
    return FORM_NAMES.get(key, key)
