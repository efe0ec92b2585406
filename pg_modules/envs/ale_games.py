"""ALE game names and ROMs: what ``env.game`` / ``env.id`` may say, and what to say when it is wrong.

Example:
    >>> ale_game_name("ALE/MsPacman-v5")
    'ms_pacman'
    >>> missing_rom("pong") is None
    True
"""

from __future__ import annotations

import functools
import os

__all__ = ["GAME_HINT", "ale_game_name", "ale_rom_ids", "game_hint", "missing_rom"]

#: what to say about an unknown game name (:func:`game_hint` adds the closest names)
GAME_HINT = (
    "is not an ALE game: use its CamelCase name (Breakout, MontezumaRevenge, ALE/Breakout-v5) or ROM id "
    '(breakout, montezuma_revenge); the ROM ids: python -c "import ale_py.roms; print(ale_py.roms.get_all_rom_ids())"'
)


def _camel_case(rom: str) -> str:
    """``"montezuma_revenge"`` -> ``"MontezumaRevenge"``, ``"tic_tac_toe_3d"`` -> ``"TicTacToe3D"`` (gymnasium's names)."""
    return "".join(part.upper() if part[:1].isdigit() else part.capitalize() for part in rom.split("_"))


def game_hint(game) -> str:
    """:data:`GAME_HINT` for ``game``, with the closest ALE game names first.

    Args:
        game: the name that is not an ALE game.

    Returns:
        The hint, naming at most three games (difflib's near misses, or failing those its looser
        matches) where any come close.

    Example:
        >>> game_hint("Breakuot").split(";")[0]
        'is not an ALE game: did you mean Breakout? Use its CamelCase name (Breakout, MontezumaRevenge, ALE/Breakout-v5) or ROM id (breakout, montezuma_revenge)'
    """
    import difflib

    key = _game_key(game) if isinstance(game, str) and game else ""
    roms = {rom.replace("_", ""): rom for rom in ale_rom_ids()}
    close: list[str] = []
    for cutoff in (0.6, 0.4) if key else ():  # the near misses; failing those, the looser matches
        close = close or [_camel_case(roms[match]) for match in difflib.get_close_matches(key, roms, n=3, cutoff=cutoff)]
    if not close:
        return GAME_HINT
    names = close[0] if len(close) == 1 else f"{', '.join(close[:-1])} or {close[-1]}"
    head, tail = GAME_HINT.split(": ", 1)
    return f"{head}: did you mean {names}? {tail[0].upper()}{tail[1:]}"


def _game_key(game: str) -> str:
    """``game`` without an ``ALE/`` prefix, ``-v<N>`` version, ``NoFrameskip`` / ``Deterministic``
    suffix, underscores and case: what :func:`ale_game_name` matches against the ROM ids."""
    name = game.split("/")[-1].split("-")[0]
    for suffix in ("NoFrameskip", "Deterministic"):
        name = name.removesuffix(suffix)
    return name.replace("_", "").lower()


def missing_rom(rom: str) -> str | None:
    """Whether the ROM file of an ALE game is where ale_py loads it from (its ``roms`` folder, or ``$ALE_ROMS_DIR``).

    Args:
        rom (str): the game's ROM id.

    Returns:
        ``None`` when the file is there, else one line naming the game and what to do.

    Example:
        >>> missing_rom("breakout") is None
        True
    """
    from ale_py import roms

    custom = os.environ.get("ALE_ROMS_DIR")
    folder = custom or os.path.dirname(roms.__file__)
    path = os.path.join(folder, f"{rom}.bin")
    if os.path.isfile(path):
        return None
    where = f"ALE_ROMS_DIR={custom}" if custom else "ale_py's ROM folder"
    fix = "unset ALE_ROMS_DIR or put the ROM there" if custom else "reinstall it: pip install --force-reinstall ale-py"
    return (
        f"the ROM of the ALE game {_camel_case(rom)} ({rom}.bin) is missing from {where} ({folder}): "
        f"ale-py >= 0.9 ships the ROMs of every game; {fix}"
    )


@functools.cache
def ale_rom_ids() -> tuple[str, ...]:
    """The ROM ids of the games shipped with ale_py (``"breakout"``, ``"montezuma_revenge"``, ...).

    Example:
        >>> "pong" in ale_rom_ids()
        True
    """
    from ale_py import roms

    return tuple(roms.get_all_rom_ids())


def ale_game_name(game: str) -> str:
    """The ALE ROM id of ``game``: a ROM id, a CamelCase name or a gymnasium ALE id.

    Matching ignores case and underscores, and a gymnasium id loses its ``ALE/`` prefix, its
    ``-v<N>`` version and the ``NoFrameskip`` / ``Deterministic`` suffixes.

    Args:
        game (str): the name.

    Returns:
        The ROM id; ``ValueError`` (one line, naming the closest games: :func:`game_hint`) on an unknown name.

    Example:
        >>> [ale_game_name(g) for g in ("Breakout", "MontezumaRevenge", "ALE/Pong-v5", "ms_pacman", "TicTacToe3D")]
        ['breakout', 'montezuma_revenge', 'pong', 'ms_pacman', 'tic_tac_toe_3d']
    """
    if not isinstance(game, str) or not game:
        raise ValueError(f"{game!r} {GAME_HINT}")
    roms = {rom.replace("_", ""): rom for rom in ale_rom_ids()}
    rom = roms.get(_game_key(game))
    if rom is None:
        raise ValueError(f"{game!r} {game_hint(game)}")
    return rom
