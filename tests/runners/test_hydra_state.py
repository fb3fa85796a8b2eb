"""`runners.hydra_state`: a sweep worker's restore of Hydra's singletons leaves the state Hydra's own
`Singleton.set_state` leaves (the same singletons, resolvers and plugin registry), without a rescan."""
from __future__ import annotations

import pickle

import pytest

from runners import hydra_state


@pytest.fixture(params=["scanned", "bare"])
def shipped_state(request):
    """The state as the joblib launcher ships it to a job (`Singleton.get_state`, pickled), from a
    submitting process that has scanned the plugins (Hydra's main: a sources registry is shipped) or
    not; the process's singletons are put back afterwards."""
    from hydra._internal.sources_registry import SourcesRegistry
    from hydra.core.plugins import Plugins
    from hydra.core.singleton import Singleton
    from omegaconf.basecontainer import BaseContainer

    import cloudpickle  # as loky pickles a job's arguments

    from runners import methods

    methods.register_resolver()  # a resolver of the suite's own, so the state has one of ours
    saved = (dict(Singleton._instances), dict(BaseContainer._resolvers))
    if request.param == "scanned":
        Plugins.instance()
    else:
        Singleton._instances = {k: v for k, v in Singleton._instances.items() if k not in (Plugins, SourcesRegistry)}
    assert (SourcesRegistry in Singleton._instances) == (request.param == "scanned")
    yield cloudpickle.dumps(Singleton.get_state())
    hydra_state.uninstall()
    Singleton._instances, BaseContainer._resolvers = saved


def _snapshot():
    from hydra.core.plugins import Plugins
    from hydra.core.singleton import Singleton
    from omegaconf.basecontainer import BaseContainer

    from hydra._internal.sources_registry import SourcesRegistry

    registry = Singleton._instances[Plugins]
    sources = {k: v.__qualname__ for k, v in Singleton._instances[SourcesRegistry].types.items()}
    return ({k.__qualname__ for k in Singleton._instances}, sorted(BaseContainer._resolvers), sources,
            {t.__name__: sorted(c.__qualname__ for c in cs) for t, cs in registry.plugin_type_to_subclass_list.items()},
            sorted(registry.class_name_to_class))


def test_restore_keeps_the_registry_and_equals_hydras(shipped_state, monkeypatch):
    from hydra.core.plugins import Plugins
    from hydra.core.singleton import Singleton

    Singleton.set_state(pickle.loads(shipped_state))  # Hydra's own restore (it scans the plugins)
    reference, registry = _snapshot(), Singleton._instances[Plugins]
    assert "JoblibLauncher" in str(reference[4]) and "methods" in reference[1] and "file" in reference[2]

    hydra_state.install()
    hydra_state.install()  # idempotent
    monkeypatch.setattr(Plugins, "_scan_all_plugins", lambda *a, **k: pytest.fail("plugins scanned again"))
    for _ in range(2):  # two jobs of one worker
        Singleton.set_state(pickle.loads(shipped_state))
        assert _snapshot() == reference
        assert Singleton._instances[Plugins] is registry
    hydra_state.uninstall()
    monkeypatch.undo()
    Singleton.set_state(pickle.loads(shipped_state))  # Hydra's again after uninstall: a new registry
    assert Singleton._instances[Plugins] is not registry and _snapshot() == reference


def test_first_restore_of_a_process_discovers_the_plugins(shipped_state):
    from hydra.core.plugins import Plugins
    from hydra.core.singleton import Singleton

    Singleton.set_state(pickle.loads(shipped_state))
    reference = _snapshot()
    Singleton._instances.pop(Plugins)  # a fresh worker: no registry yet
    hydra_state.install()
    Singleton.set_state(pickle.loads(shipped_state))
    assert Plugins in Singleton._instances and _snapshot() == reference
