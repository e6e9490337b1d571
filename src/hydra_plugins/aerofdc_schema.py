"""aerofdc's config schema (aerofdc.config.Config) as Hydra's `schema`, the first entry of
conf/config.yaml's defaults list: every setting's default.

Stored as a plain mapping, untyped: composition only merges, and aerofdc.config.validate types
the result, so a bad value is refused the same way, in one line naming its key, whether it came
from a command line, params.yaml or `dvc exp run -S`. Hydra imports each module of the
`hydra_plugins` namespace before its first composition in a process, so the schema is there
wherever conf/ is composed: a `pipelines/` script, `make params` (aerofdc.config.compose) and
`dvc exp run` (dvc.utils.hydra.load_hydra_plugins)."""

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from aerofdc.config import Config

ConfigStore.instance().store(
    name="schema", node=OmegaConf.to_container(OmegaConf.structured(Config)), provider="aerofdc"
)
