//! The hidden `tonus __role`: one role's process, as the supervisor starts it.

use crate::devices;
use anyhow::Context;
use std::process::ExitCode;
use std::time::Duration;
use tonus_device::load_session_of;
use tonus_ipc::{Namespace, signals};
use tonus_roles::Role;

/// A role's process: `tonus __role ROLE ...` as the supervisor starts it
/// ([`tonus_roles::RoleCommand`]); its reports on stdout, one per trainer.
pub(crate) fn run(args: &tonus_roles::RoleCommand) -> anyhow::Result<ExitCode> {
    signals::install();
    tonus_ipc::check_base(&args.namespace).map_err(|e| anyhow::anyhow!("--namespace: {e}"))?;
    let namespace = args.namespace.as_str();
    // A role loads only the trainers it serves.
    let session = load_session_of(&args.session, devices::DEVICES, |id| {
        args.trainers.iter().any(|t| t == id)
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let trainers = args
        .trainers
        .iter()
        .map(|id| {
            session
                .trainer(id)
                .with_context(|| format!("no trainer {id:?} in {}", args.session.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let clock = args.clock;
    let mut code = ExitCode::SUCCESS;
    let reports: Vec<String> = match args.role {
        Role::Driver => {
            let reports = tonus_driver::run(
                &session,
                &trainers,
                namespace,
                &tonus_driver::DriverOptions {
                    clock,
                    duration_s: args.duration_s,
                    startup_timeout: tonus_roles::STARTUP_TIMEOUT,
                    lockstep_timeout: tonus_roles::LOCKSTEP_TIMEOUT,
                    recorded: args.recorded.clone(),
                    realtime: args.realtime,
                },
            )?;
            if reports.iter().any(|r| r.device_fault.is_some()) {
                code = ExitCode::from(tonus_driver::EXIT_DEVICE_FAULT);
            }
            reports
                .iter()
                .map(serde_json::to_string)
                .collect::<Result<_, _>>()?
        }
        Role::Controller => tonus_controller::run(
            &session,
            &trainers,
            namespace,
            &tonus_controller::ControllerOptions {
                clock,
                lockstep_reference_wait: tonus_roles::LOCKSTEP_REFERENCE_WAIT,
                trace_dir: args.trace_dir.clone(),
                duration_s: args.duration_s,
                realtime: args.realtime,
            },
        )?
        .iter()
        .map(serde_json::to_string)
        .collect::<Result<_, _>>()?,
        Role::BehaviourHost => {
            let s = &session.file.session;
            let mut behaviour_override = Vec::new();
            for b in &args.behaviours {
                let entries = tonus_plugin_host::entries_from_args(&b.sets)
                    .map_err(|e| anyhow::anyhow!(e))?;
                behaviour_override.push(tonus_behaviour_host::Override {
                    trainer: b.trainer.clone(),
                    behaviour: b.behaviour.clone(),
                    entries,
                });
            }
            tonus_behaviour_host::run(
                &session,
                &trainers,
                namespace,
                &tonus_behaviour_host::HostOptions {
                    clock,
                    crossfade_s: s.crossfade_ms.get() * 1e-3,
                    step_budget: Duration::try_from_secs_f64(s.step_budget_us.get() * 1e-6)
                        .map_err(|_| anyhow::anyhow!("step_budget_us: out of range"))?,
                    reload: s.reload_plugins,
                    shadow_steps: tonus_roles::SHADOW_STEPS,
                    hold_at_cycle: args.hold_at_cycle,
                    behaviour_override,
                    realtime: args.realtime,
                },
            )?
            .iter()
            .map(serde_json::to_string)
            .collect::<Result<_, _>>()?
        }
        Role::Recorder => {
            // Its trainer's group (`trainers`) and which one it records.
            let ids: Vec<&str> = trainers.iter().map(|t| t.id.as_str()).collect();
            let group = tonus_recorder::Group::of(namespace, &ids, &args.recorded)?;
            let trainer = trainers[group.slot];
            let ns = Namespace::trainer(namespace, &trainer.id)?;
            let out = args.out.clone().context("the recorder needs --out FILE")?;
            let opts = tonus_recorder::Options {
                out,
                overwrite: args.overwrite,
                period_ns: (1e9 / trainer.profile.device().rate_hz.get()).round() as u64,
                joints: trainer.profile.limits().len(),
                metadata: tonus_recorder::provenance::metadata(&session, trainer, clock),
            };
            vec![serde_json::to_string(&tonus_recorder::run(
                &ns, &group, &opts,
            )?)?]
        }
        Role::Supervisor => anyhow::bail!("the supervisor is not a role to play"),
    };
    for r in reports {
        println!("{r}");
    }
    Ok(code)
}
