# Composed by Hydra: `pipeline` runs one identification; `pipeline sweep=NAME` runs a study.
# `schema` (pipeline/config.py, derived from pipeline/settings.py) types every group and override.
defaults:
  - schema
  - model: boucwen
  - data: simulated
  - de: default
  - cluster: local
  - store: zarr
  - _self_
  # none by default; `sweep=NAME` and `+sweep=NAME` alike choose one of conf/sweep/
  - sweep: null

# root of every seed in a run or sweep: runs derive their generators from it and their key
seed: 0

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    # --multirun: one numbered folder per job
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  # the app writes .hydra/config.yaml and overrides.yaml itself, once the command is accepted and the
  # store is locked: a refused command leaves the output folder as it was
  output_subdir: null
  job:
    name: pipeline
    chdir: false
  job_logging:
    handlers:
      # pipeline.log appears with the first line logged, not before the command is accepted
      file: {delay: true}
    loggers:
      # the scheduler's and workers' routine INFO lines would bury the progress bar and results
      distributed: {level: WARNING}
      numba: {level: WARNING}
  help:
    app_name: pipeline
    template: |-
      pipeline: identify hysteretic (Bouc-Wen) oscillators from input/output records by differential
      evolution, one run or a whole sweep of runs dispatched on Dask, every run stored in one Zarr store
      with the tables and figures built from it.

      Usage:
        pipeline [sweep=NAME] [KEY=VALUE ...]      (python -m pipeline ... is the same)
        pipeline --multirun KEY=A,B ...            one job per combination, in outputs/multirun/
        pipeline report DIR | loaders NAME OUT | surrogate OUT | bench    (each takes --help)

      Without sweep=NAME: one identification of the paper's reference system on noise-free data.
      Sweeps (sweep=NAME, with or without a leading +):
        noise            Table 4: output noise at NSR 0.1-100 %, 20 seeds per level
        equation_noise   an unmeasured force disturbance, and noise on the measured input
        ranges           Tables 1-3: three stages of 100 runs, range reduced by eq. 13
        paper            noise, equation_noise and ranges into one store
        de_settings      13 DE settings x 20 seeds: success rate, evaluations to target
        experimental     section 8 on the surrogate valve plant (Table 5, two-step fit)
        identify         any dataset: data.path=FILE model=NAME
        diagnose         sim-to-real gap: data.path=FILE model=NAME diagnose.heldout=LABEL
        blind            the diagnosis checked on withheld-effect datasets
        silverbox, boucwen_benchmark    the real-data identifications
        mr_damper_keio, mr_damper_dyke, mr_damper_dyke_constant, mr_damper_labcontrol, rc_column,
        duffing_beam                    hysteretic real data (README "Real datasets")

      Common overrides:
        sweep.seeds=K  de.generations=G  de.pop_size=S  de.F=0.5  de.CR=0.9  de=paper|default|best|jde
        cluster=local|address|slurm|pbs|sync  cluster.n_workers=W  cluster.address=tcp://HOST:PORT
        model=NAME  model.params.NAME.lower=..  .upper=..  .free=false
        data.path=FILE  data.n_samples=N  data.input_hold=zoh|linear|bandlimited  seed=S
        data.box=auto|model  a measured record's search box: from the record unless bounds are set
        hydra.run.dir=DIR   the output folder; rerunning into it resumes the sweep

      Examples:
        pipeline sweep=noise sweep.seeds=2 de.generations=50
        pipeline sweep=identify data.path=data.zarr model=linear hydra.run.dir=outputs/fit
        pipeline --multirun sweep=noise de.F=0.5,0.9 sweep.seeds=4

      Configuration groups (GROUP=OPTION):

      $APP_CONFIG_GROUPS

      Every setting with its value: pipeline --cfg job [KEY=VALUE ...]
