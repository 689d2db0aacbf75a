//! A canonical text form of [`Config`], for checkpoint files.
//!
//! One `key = value` line per field, in a fixed order, under the dotted names validation
//! errors use (`manager.td3.actor_lr`, `task.action_scale`, `world_model.layer_decay`):
//!
//! ```text
//! # ites config v1
//! algo = ites
//! task.obs_dim = 30
//! task.action_scale = 30,30,30,30,30,30,30,30
//! ...
//! world_model.schedule = budget
//! world_model.schedule.epochs = 2
//! world_model.schedule.samples = 500
//! ...
//! ```
//!
//! Numbers are written with Rust's `{}` (the shortest decimal that reads back to the same
//! bits), vectors as comma-separated lists (an empty vector as an empty value), choices by
//! name, booleans as `true`/`false`. Reading ignores blank lines and `#` comment lines and
//! wants every key exactly once: a missing, repeated or unknown key, an unparsable value or
//! a configuration [`Config::validate`] refuses is an error, so
//! `Config::from_text(&c.to_text()) == Ok(c)` bit for bit.
//!
//! One list of fields, [`fields`], drives both directions; it takes every struct apart
//! without `..`, so a field added to [`Config`] does not compile until it has a key here.

use std::collections::BTreeMap;
use std::collections::btree_map::Entry;

use super::config::{
    AdjacencyConfig, Algo, Config, ControllerConfig, CostModelConfig, IntrinsicReward, ManagerConfig, Preset,
    ScheduleConfig, Task, WmSchedule, WorldModelConfig,
};
use super::error::Error;
use crate::rl::PidConfig;
use crate::rl::td3::{Td3Config, Td3FieldNames};

/// The first line [`Config::to_text`] writes.
const HEADER: &str = "# ites config v1";

impl Config {
    /// The canonical text form: one `key = value` line per field in a fixed order, after a
    /// `# ites config v1` comment line (see the module documentation).
    pub fn to_text(&self) -> String {
        let mut w = Writer(format!("{HEADER}\n"));
        fields(&mut self.clone(), &mut w);
        w.0
    }

    /// The configuration written by [`Config::to_text`]. Blank lines and lines starting with
    /// `#` are ignored; every other line is `key = value`. The error names the key that is
    /// missing, repeated or unparsable (or the field [`Config::validate`] refuses); a line
    /// that is not `key = value` or an unknown key is an error on the field `text`.
    pub fn from_text(text: &str) -> Result<Config, Error> {
        let mut lines = BTreeMap::new();
        for (i, raw) in text.lines().enumerate() {
            let (number, line) = (i + 1, raw.trim());
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((key, value)) = line.split_once('=') else {
                return Err(syntax(format!("line {number}: expected `key = value`, found `{line}`")));
            };
            let key = key.trim();
            if key.is_empty() {
                return Err(syntax(format!("line {number}: no key before `=`")));
            }
            match lines.entry(key) {
                Entry::Vacant(e) => {
                    e.insert(Line { number, value: value.trim(), repeated: None });
                }
                Entry::Occupied(mut e) => {
                    e.get_mut().repeated.get_or_insert(number);
                }
            }
        }
        let mut r = Reader { lines, error: None };
        let mut c = Config::preset(Preset::Tiny, Algo::Ites, Task::antmaze(25.0));
        fields(&mut c, &mut r);
        if let Some(e) = r.error {
            return Err(e);
        }
        if let Some((key, line)) = r.lines.iter().min_by_key(|(_, l)| l.number) {
            return Err(syntax(format!("line {}: unknown key `{key}`", line.number)));
        }
        c.validate()?;
        Ok(c)
    }

    /// FNV-1a (64 bits) of [`Config::to_text`]: equal configurations hash equal, and any
    /// change of a field changes the text it is hashed from.
    pub fn text_hash(&self) -> u64 {
        fnv1a64(self.to_text().as_bytes())
    }
}

/// Every field of `c` under its key, in the order of the text form.
fn fields(c: &mut Config, v: &mut impl Visitor) {
    let Config {
        algo,
        task,
        manager,
        controller,
        cost_model,
        world_model,
        adjacency,
        pid,
        cost_window,
        input_limit,
        memory_limit,
        // An execution setting that changes no result: not part of the text (or its hash).
        threads: _,
        schedule,
    } = c;
    v.field("algo", algo);

    let Task {
        obs_dim,
        goal_dim,
        action_dim,
        action_scale,
        goal_in_obs,
        controller_sees_xy,
        subgoal_scale,
        episode_len,
        cost_limit,
    } = task;
    v.field("task.obs_dim", obs_dim);
    v.field("task.goal_dim", goal_dim);
    v.field("task.action_dim", action_dim);
    v.field("task.action_scale", action_scale);
    v.field("task.goal_in_obs", goal_in_obs);
    v.field("task.controller_sees_xy", controller_sees_xy);
    v.field("task.subgoal_scale", subgoal_scale);
    v.field("task.episode_len", episode_len);
    v.field("task.cost_limit", cost_limit);

    let ManagerConfig { td3, period, train_freq, reward_scale, goal_loss_coeff, beta_cost_model } = manager;
    td3_fields(td3, &crate::td3_field_names!("manager.td3."), v);
    v.field("manager.period", period);
    v.field("manager.train_freq", train_freq);
    v.field("manager.reward_scale", reward_scale);
    v.field("manager.goal_loss_coeff", goal_loss_coeff);
    v.field("manager.beta_cost_model", beta_cost_model);

    let ControllerConfig { td3, reward, reward_scale, beta_imagination, img_horizon } = controller;
    td3_fields(td3, &crate::td3_field_names!("controller.td3."), v);
    v.field("controller.reward", reward);
    v.field("controller.reward_scale", reward_scale);
    v.field("controller.beta_imagination", beta_imagination);
    v.field("controller.img_horizon", img_horizon);

    let CostModelConfig { hidden, lr, weight_decay, batch, capacity } = cost_model;
    v.field("cost_model.hidden", hidden);
    v.field("cost_model.lr", lr);
    v.field("cost_model.weight_decay", weight_decay);
    v.field("cost_model.batch", batch);
    v.field("cost_model.capacity", capacity);

    let WorldModelConfig {
        members,
        elites,
        hidden,
        lr,
        batch,
        holdout_ratio,
        max_epochs_since_update,
        layer_decay,
        schedule: wm_schedule,
        train_every_episodes,
        capacity,
    } = world_model;
    v.field("world_model.members", members);
    v.field("world_model.elites", elites);
    v.field("world_model.hidden", hidden);
    v.field("world_model.lr", lr);
    v.field("world_model.batch", batch);
    v.field("world_model.holdout_ratio", holdout_ratio);
    v.field("world_model.max_epochs_since_update", max_epochs_since_update);
    v.field("world_model.layer_decay", layer_decay);
    schedule_fields(wm_schedule, v);
    v.field("world_model.train_every_episodes", train_every_episodes);
    v.field("world_model.capacity", capacity);

    let AdjacencyConfig {
        max_cells,
        hidden,
        embedding,
        lr,
        epochs,
        batch,
        discretization,
        margin_pos,
        margin_neg,
        trajectory_capacity,
    } = adjacency;
    v.field("adjacency.max_cells", max_cells);
    v.field("adjacency.hidden", hidden);
    v.field("adjacency.embedding", embedding);
    v.field("adjacency.lr", lr);
    v.field("adjacency.epochs", epochs);
    v.field("adjacency.batch", batch);
    v.field("adjacency.discretization", discretization);
    v.field("adjacency.margin_pos", margin_pos);
    v.field("adjacency.margin_neg", margin_neg);
    v.field("adjacency.trajectory_capacity", trajectory_capacity);

    let PidConfig { kp, ki, kd, d_delay, alpha_p, alpha_d, init, cost_limit } = pid;
    v.field("pid.kp", kp);
    v.field("pid.ki", ki);
    v.field("pid.kd", kd);
    v.field("pid.d_delay", d_delay);
    v.field("pid.alpha_p", alpha_p);
    v.field("pid.alpha_d", alpha_d);
    v.field("pid.init", init);
    v.field("pid.cost_limit", cost_limit);

    v.field("cost_window", cost_window);
    v.field("input_limit", input_limit);
    v.field("memory_limit", memory_limit);

    let ScheduleConfig {
        exploration_steps,
        pretrain_rounds,
        cm_pretrain_iterations,
        eval_every_steps,
        eval_episodes,
    } = schedule;
    v.field("schedule.exploration_steps", exploration_steps);
    v.field("schedule.pretrain_rounds", pretrain_rounds);
    v.field("schedule.cm_pretrain_iterations", cm_pretrain_iterations);
    v.field("schedule.eval_every_steps", eval_every_steps);
    v.field("schedule.eval_episodes", eval_episodes);
}

/// The fields of a TD3 configuration under the names validation gives them.
fn td3_fields(t: &mut Td3Config, n: &Td3FieldNames, v: &mut impl Visitor) {
    let Td3Config {
        hidden,
        actor_lr,
        critic_lr,
        critic_weight_decay,
        gamma,
        tau,
        policy_noise,
        noise_clip,
        expl_sigma,
        policy_delay,
        batch,
        buffer_capacity,
    } = t;
    v.field(n.hidden, hidden);
    v.field(n.actor_lr, actor_lr);
    v.field(n.critic_lr, critic_lr);
    v.field(n.critic_weight_decay, critic_weight_decay);
    v.field(n.gamma, gamma);
    v.field(n.tau, tau);
    v.field(n.policy_noise, policy_noise);
    v.field(n.noise_clip, noise_clip);
    v.field(n.expl_sigma, expl_sigma);
    v.field(n.policy_delay, policy_delay);
    v.field(n.batch, batch);
    v.field(n.buffer_capacity, buffer_capacity);
}

/// The world-model schedule: its variant's name, then the keys of that variant only.
fn schedule_fields(s: &mut WmSchedule, v: &mut impl Visitor) {
    let mut kind = match *s {
        WmSchedule::Reference { .. } => ScheduleKind::Reference,
        WmSchedule::Budget { .. } => ScheduleKind::Budget,
    };
    v.field("world_model.schedule", &mut kind);
    *s = match kind {
        ScheduleKind::Reference => {
            let mut max_epochs = if let WmSchedule::Reference { max_epochs } = *s { max_epochs } else { 0 };
            v.field("world_model.schedule.max_epochs", &mut max_epochs);
            WmSchedule::Reference { max_epochs }
        }
        ScheduleKind::Budget => {
            let (mut epochs, mut samples) =
                if let WmSchedule::Budget { epochs, samples } = *s { (epochs, samples) } else { (0, 0) };
            v.field("world_model.schedule.epochs", &mut epochs);
            v.field("world_model.schedule.samples", &mut samples);
            WmSchedule::Budget { epochs, samples }
        }
    };
}

/// What [`fields`] applies to each field: writing it out or reading it in.
trait Visitor {
    fn field<T: Value>(&mut self, key: &'static str, value: &mut T);
}

/// A field's type as text.
trait Value: Sized {
    /// Appends the canonical text of `self`.
    fn write(&self, out: &mut String);
    /// The value `s` (already trimmed) stands for.
    fn read(s: &str) -> Option<Self>;
    /// What a readable value looks like, for errors.
    fn expected() -> String;
}

impl Value for usize {
    fn write(&self, out: &mut String) {
        out.push_str(&self.to_string());
    }
    fn read(s: &str) -> Option<usize> {
        s.parse().ok()
    }
    fn expected() -> String {
        "a non-negative integer".into()
    }
}

impl Value for f32 {
    fn write(&self, out: &mut String) {
        out.push_str(&self.to_string());
    }
    fn read(s: &str) -> Option<f32> {
        s.parse().ok()
    }
    fn expected() -> String {
        "a number".into()
    }
}

impl Value for f64 {
    fn write(&self, out: &mut String) {
        out.push_str(&self.to_string());
    }
    fn read(s: &str) -> Option<f64> {
        s.parse().ok()
    }
    fn expected() -> String {
        "a number".into()
    }
}

impl Value for bool {
    fn write(&self, out: &mut String) {
        out.push_str(if *self { "true" } else { "false" });
    }
    fn read(s: &str) -> Option<bool> {
        s.parse().ok()
    }
    fn expected() -> String {
        "`true` or `false`".into()
    }
}

/// A list element: a number.
trait Element: Value {}
impl Element for usize {}
impl Element for f32 {}

impl<T: Element> Value for Vec<T> {
    fn write(&self, out: &mut String) {
        for (i, x) in self.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            x.write(out);
        }
    }
    fn read(s: &str) -> Option<Vec<T>> {
        if s.is_empty() {
            return Some(Vec::new());
        }
        s.split(',').map(|x| T::read(x.trim())).collect()
    }
    fn expected() -> String {
        format!("a comma-separated list, each entry {}", T::expected())
    }
}

/// A choice written by name.
trait Word: Copy + 'static {
    fn name(self) -> &'static str;
    fn parse(s: &str) -> Option<Self>;
    fn names() -> Vec<&'static str>;
}

macro_rules! word_value {
    ($($t:ty),*) => {$(
        impl Value for $t {
            fn write(&self, out: &mut String) {
                out.push_str(Word::name(*self));
            }
            fn read(s: &str) -> Option<$t> {
                <$t as Word>::parse(s)
            }
            fn expected() -> String {
                format!("one of {}", <$t as Word>::names().join(", "))
            }
        }
    )*};
}
word_value!(Algo, IntrinsicReward, ScheduleKind);

impl Word for Algo {
    fn name(self) -> &'static str {
        Algo::name(self)
    }
    fn parse(s: &str) -> Option<Algo> {
        Algo::parse(s)
    }
    fn names() -> Vec<&'static str> {
        Algo::ALL.iter().map(|a| a.name()).collect()
    }
}

/// A choice named by one table: each variant once, with its name.
trait Named: Copy + PartialEq + 'static {
    const NAMES: &'static [(Self, &'static str)];
}

impl<T: Named> Word for T {
    fn name(self) -> &'static str {
        T::NAMES.iter().find(|(x, _)| *x == self).map(|(_, n)| *n).expect("every variant has a name")
    }
    fn parse(s: &str) -> Option<T> {
        T::NAMES.iter().find(|(_, n)| *n == s).map(|(x, _)| *x)
    }
    fn names() -> Vec<&'static str> {
        T::NAMES.iter().map(|(_, n)| *n).collect()
    }
}

impl Named for IntrinsicReward {
    const NAMES: &'static [(IntrinsicReward, &'static str)] = &[
        (IntrinsicReward::Distance, "distance"),
        (IntrinsicReward::SquaredDistanceActionPenalty, "squared_distance_action_penalty"),
    ];
}

/// The variant of a [`WmSchedule`], without its fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ScheduleKind {
    Reference,
    Budget,
}

impl Named for ScheduleKind {
    const NAMES: &'static [(ScheduleKind, &'static str)] =
        &[(ScheduleKind::Reference, "reference"), (ScheduleKind::Budget, "budget")];
}

/// Writes `key = value` lines.
struct Writer(String);

impl Visitor for Writer {
    fn field<T: Value>(&mut self, key: &'static str, value: &mut T) {
        let mut text = String::new();
        value.write(&mut text);
        self.0.push_str(key);
        self.0.push_str(if text.is_empty() { " =" } else { " = " });
        self.0.push_str(&text);
        self.0.push('\n');
    }
}

/// One `key = value` line of the input.
struct Line<'a> {
    /// 1-based line number.
    number: usize,
    value: &'a str,
    /// The line number of the key's second occurrence, if any.
    repeated: Option<usize>,
}

/// Takes each field's line out of `lines` and parses it; stops at the first error.
struct Reader<'a> {
    lines: BTreeMap<&'a str, Line<'a>>,
    error: Option<Error>,
}

impl Visitor for Reader<'_> {
    fn field<T: Value>(&mut self, key: &'static str, value: &mut T) {
        if self.error.is_some() {
            return;
        }
        let message = match self.lines.remove(key) {
            None => "is missing".to_string(),
            Some(Line { number, repeated: Some(again), .. }) => {
                format!("is given twice (lines {number} and {again})")
            }
            Some(line) => match T::read(line.value) {
                Some(x) => {
                    *value = x;
                    return;
                }
                None => format!("line {}: `{}` is not {}", line.number, line.value, T::expected()),
            },
        };
        self.error = Some(Error::Config { field: key, message });
    }
}

fn syntax(message: String) -> Error {
    Error::Config { field: "text", message }
}

/// FNV-1a, 64 bits.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Collects the keys [`fields`] visits.
    struct Keys(Vec<&'static str>);

    impl Visitor for Keys {
        fn field<T: Value>(&mut self, key: &'static str, _: &mut T) {
            self.0.push(key);
        }
    }

    fn keys(c: &Config) -> Vec<&'static str> {
        let mut k = Keys(Vec::new());
        fields(&mut c.clone(), &mut k);
        k.0
    }

    /// `c` reads back from its text equal, bit for bit, with the same text and hash.
    fn round_trips(c: &Config, what: &str) {
        let text = c.to_text();
        let back = Config::from_text(&text).unwrap_or_else(|e| panic!("{what}: {e}\n{text}"));
        assert_eq!(&back, c, "{what}");
        // Debug prints every float in its shortest round-tripping form (and -0 as -0.0).
        assert_eq!(format!("{back:?}"), format!("{c:?}"), "{what}");
        assert_eq!(back.to_text(), text, "{what}");
        assert_eq!(back.text_hash(), c.text_hash(), "{what}");
    }

    fn base() -> Config {
        Config::preset(Preset::Tiny, Algo::Ites, Task::antmaze(25.0))
    }

    /// `text` with the line of `key` replaced by `line` (or removed).
    fn edit(text: &str, key: &str, line: Option<&str>) -> String {
        let mut found = false;
        let mut out = String::new();
        for l in text.lines() {
            if l.split_once('=').is_some_and(|(k, _)| k.trim() == key) {
                found = true;
                if let Some(new) = line {
                    out.push_str(new);
                    out.push('\n');
                }
            } else {
                out.push_str(l);
                out.push('\n');
            }
        }
        assert!(found, "no line for {key}");
        out
    }

    fn error_field(text: &str) -> (&'static str, String) {
        match Config::from_text(text) {
            Err(Error::Config { field, message }) => (field, message),
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn every_preset_and_algo_round_trips() {
        for p in Preset::ALL {
            for a in Algo::ALL {
                let what = format!("{} {}", p.name(), a.name());
                let mut c = Config::preset(p, a, Task::antmaze(25.0));
                round_trips(&c, &what);
                c.set("manager.td3.actor_lr", "0.00031").unwrap();
                c.set("controller.td3.gamma", "0.30000000000000004").unwrap();
                c.set("task.cost_limit", "7.3").unwrap();
                c.set("controller.beta_imagination", "0.123456789").unwrap();
                c.set("pid.kp", "1e-300").unwrap();
                c.set("input_limit", "9.87654e29").unwrap();
                c.set("memory_limit", &usize::MAX.to_string()).unwrap();
                c.set("schedule.pretrain_rounds", "0").unwrap();
                round_trips(&c, &format!("{what} after set"));
                // Fields `set` does not reach: choices, booleans, vectors, -0.
                c.controller.reward = IntrinsicReward::SquaredDistanceActionPenalty;
                c.task.controller_sees_xy = true;
                c.task.action_scale[0] = 1.0 / 3.0;
                c.world_model.layer_decay[0] = f32::MIN_POSITIVE;
                c.pid.init = -0.0;
                round_trips(&c, &format!("{what} after edits"));
                c.world_model.schedule = WmSchedule::Reference { max_epochs: 7 };
                round_trips(&c, &format!("{what} reference schedule"));
            }
        }
    }

    #[cfg(feature = "sim")]
    #[test]
    fn built_in_tasks_round_trip() {
        use crate::sim::registry;
        for name in registry::names() {
            let task = crate::train::task_from_spec(registry::make(name).unwrap().spec());
            for a in Algo::ALL {
                let c = Config::preset(crate::train::preset_for_env(name), a, task.clone());
                round_trips(&c, &format!("{name} {}", a.name()));
            }
        }
    }

    #[test]
    fn every_line_has_a_distinct_key() {
        let mut c = base();
        for schedule in
            [WmSchedule::Budget { epochs: 2, samples: 500 }, WmSchedule::Reference { max_epochs: 0 }]
        {
            c.world_model.schedule = schedule;
            let text = c.to_text();
            assert_eq!(text.lines().next(), Some(HEADER));
            let mut seen = std::collections::BTreeSet::new();
            let lines: Vec<&str> = text.lines().skip(1).collect();
            for l in &lines {
                let (k, _) = l.split_once(" =").unwrap_or_else(|| panic!("not `key = value`: {l}"));
                assert!(seen.insert(k), "{k} twice");
            }
            assert_eq!(lines.len(), keys(&c).len());
            assert!(seen.iter().copied().eq(keys(&c).into_iter().collect::<std::collections::BTreeSet<_>>()));
        }
        // The keys of the schedule's variant only.
        let k = keys(&c);
        assert!(k.contains(&"world_model.schedule.max_epochs"));
        assert!(!k.contains(&"world_model.schedule.epochs"));
    }

    #[test]
    fn text_form_is_as_documented() {
        let mut c = base();
        c.task.goal_in_obs.clear();
        let text = c.to_text();
        for line in [
            "algo = ites",
            "task.action_scale = 30,30,30,30,30,30,30,30",
            "task.goal_in_obs =",
            "task.controller_sees_xy = false",
            "manager.td3.hidden = 32,32",
            "controller.reward = distance",
            "world_model.layer_decay = 0.000025,0.00005,0.0001",
            "world_model.schedule = budget",
            "world_model.schedule.epochs = 2",
            "world_model.schedule.samples = 500",
            "input_limit = 1000000",
        ] {
            assert!(text.lines().any(|l| l == line), "no line `{line}` in\n{text}");
        }
    }

    #[test]
    fn comments_blank_lines_and_spacing_are_ignored() {
        let c = base();
        let mut text = String::from("# a checkpoint\n\n");
        for l in c.to_text().lines() {
            let (k, v) = l.split_once('=').map_or((l, None), |(k, v)| (k, Some(v)));
            match v {
                Some(v) => text.push_str(&format!("  {}={}  \r\n  # between\n\n", k.trim(), v.trim())),
                None => text.push_str(&format!("{l}\n")),
            }
        }
        assert_eq!(Config::from_text(&text).unwrap(), c);
    }

    #[test]
    fn errors_name_the_key() {
        let text = base().to_text();
        let cases: Vec<(&str, String)> = vec![
            ("manager.td3.tau", edit(&text, "manager.td3.tau", None)),
            ("cost_window", format!("{text}cost_window = 10\n")),
            ("adjacency.lr", edit(&text, "adjacency.lr", Some("adjacency.lr = abc"))),
            ("task.action_scale", edit(&text, "task.action_scale", Some("task.action_scale = 30,x,30"))),
            ("task.goal_in_obs", edit(&text, "task.goal_in_obs", Some("task.goal_in_obs = 0,-1"))),
            (
                "task.controller_sees_xy",
                edit(&text, "task.controller_sees_xy", Some("task.controller_sees_xy = 1")),
            ),
            ("algo", edit(&text, "algo", Some("algo = nope"))),
            ("controller.reward", edit(&text, "controller.reward", Some("controller.reward = far"))),
            // Out of range: the validation error names the field.
            (
                "world_model.holdout_ratio",
                edit(&text, "world_model.holdout_ratio", Some("world_model.holdout_ratio = 1.5")),
            ),
            ("manager.td3.gamma", edit(&text, "manager.td3.gamma", Some("manager.td3.gamma = 1"))),
            // Another schedule variant wants its own keys.
            (
                "world_model.schedule.max_epochs",
                edit(&text, "world_model.schedule", Some("world_model.schedule = reference")),
            ),
            // Syntax problems and unknown keys are errors on the text.
            ("text", format!("{text}manager.td3.buffer_size = 10\n")),
            ("text", format!("{text}just words\n")),
            ("text", format!("{text} = 3\n")),
        ];
        for (field, input) in &cases {
            let (f, message) = error_field(input);
            assert_eq!(f, *field, "{message}");
        }
        let (_, message) = error_field(&format!("{text}manager.td3.buffer_size = 10\n"));
        assert!(message.contains("manager.td3.buffer_size"), "{message}");
        let (_, message) = error_field(&format!("{text}cost_window = 10\n"));
        assert!(message.contains("twice"), "{message}");
        // The keys of the other schedule variant are unknown.
        let (f, message) = error_field(&format!("{text}world_model.schedule.max_epochs = 3\n"));
        assert_eq!(f, "text");
        assert!(message.contains("world_model.schedule.max_epochs"), "{message}");
        assert_eq!(error_field("").0, "algo");
    }

    #[test]
    fn hash_follows_every_field() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        let c = base();
        assert_eq!(c.text_hash(), c.clone().text_hash());
        let mut d = c.clone();
        d.set("adjacency.epochs", "3").unwrap();
        assert_ne!(d.text_hash(), c.text_hash());
        let mut e = c.clone();
        e.pid.init = -0.0;
        assert_ne!(e.text_hash(), c.text_hash());
        let mut f = c.clone();
        f.algo = Algo::Hrac;
        assert_ne!(f.text_hash(), c.text_hash());
    }
}
