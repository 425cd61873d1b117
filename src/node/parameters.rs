//! The node's parameters over ROS 2: declared with ros2-client (its store keeps the values and
//! publishes `/parameter_events`), the six parameter services served here. ros2-client's own
//! services describe every parameter as writable with no description; these answer `ros2 param
//! describe` with each parameter's description and whether it is read at start (read only),
//! and check a `set_parameters_atomically` request as a whole.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use anyhow::Result;
use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces::{
    DescribeParametersRequest, DescribeParametersResponse, GetParameterTypesRequest, GetParameterTypesResponse, GetParametersRequest, GetParametersResponse, ListParametersRequest,
    ListParametersResponse, ListParametersResult, SetParametersAtomicallyResponse, SetParametersRequest, SetParametersResponse,
};
use ros2_client::{Name, Node, NodeOptions, Parameter, ParameterValue as RosValue, QosProfile, Server, ServiceMapping, ServiceTypeName};
use ros2_client::qos::History;

use crate::params::{applies_while_running, closed_range, ParamValue, Params, USE_SIM_TIME};


pub fn to_ros_value(v: &ParamValue) -> RosValue {
    match v {
        ParamValue::Bool(b) => RosValue::Boolean(*b),
        ParamValue::Integer(i) => RosValue::Integer(*i),
        ParamValue::Double(d) => RosValue::Double(*d),
        ParamValue::String(s) => RosValue::String(s.clone()),
        ParamValue::DoubleArray(a) => RosValue::DoubleArray(a.clone()),
        ParamValue::IntegerArray(a) => RosValue::IntegerArray(a.clone()),
        ParamValue::StringArray(a) => RosValue::StringArray(a.clone()),
        ParamValue::BoolArray(a) => RosValue::BooleanArray(a.clone()),
    }
}

fn from_ros_value(v: &RosValue) -> Option<ParamValue> {
    Some(match v {
        RosValue::Boolean(b) => ParamValue::Bool(*b),
        RosValue::Integer(i) => ParamValue::Integer(*i),
        RosValue::Double(d) => ParamValue::Double(*d),
        RosValue::String(s) => ParamValue::String(s.clone()),
        RosValue::DoubleArray(a) => ParamValue::DoubleArray(a.clone()),
        RosValue::IntegerArray(a) => ParamValue::IntegerArray(a.clone()),
        RosValue::StringArray(a) => ParamValue::StringArray(a.clone()),
        RosValue::BooleanArray(a) => ParamValue::BoolArray(a.clone()),
        RosValue::NotSet | RosValue::ByteArray(_) => return None,
    })
}

/// The parameters as set through the parameter services, and the names set since the worker
/// last took them.
pub struct SettableParams {
    state: Mutex<SetState>,
    /// The values at start: their types, and the values of the parameters read only then.
    declared: HashMap<String, RosValue>,
}

#[derive(Clone)]
struct SetState {
    params: Params,
    /// Names whose value changed since the worker last took them, in the order set.
    changed: Vec<String>,
}

fn type_name(v: &RosValue) -> &'static str {
    match v {
        RosValue::NotSet => "not set",
        RosValue::Boolean(_) => "a bool",
        RosValue::Integer(_) => "an integer",
        RosValue::Double(_) => "a double",
        RosValue::String(_) => "a string",
        RosValue::ByteArray(_) => "a byte array",
        RosValue::BooleanArray(_) => "a bool array",
        RosValue::IntegerArray(_) => "an integer array",
        RosValue::DoubleArray(_) => "a double array",
        RosValue::StringArray(_) => "a string array",
    }
}

impl SettableParams {
    pub fn new(params: Params) -> Self {
        let declared = params.entries().iter().map(|e| (e.name.clone(), to_ros_value(&e.value))).collect();
        SettableParams { state: Mutex::new(SetState { params, changed: Vec::new() }), declared }
    }

    /// `base` with the `changes` made, if each is of its parameter's type and may change now,
    /// and the whole is valid: the rules of ros2-client's store (declared, same type) and ff3d's.
    fn changed(&self, base: &Params, changes: &[(&str, &RosValue)]) -> Result<Params, String> {
        let mut next = base.clone();
        for &(name, v) in changes {
            // `ros2 param delete` sends a value not set.
            if matches!(v, RosValue::NotSet) {
                return Err(format!("'{name}' is declared by ff3d and cannot be deleted"));
            }
            if name == USE_SIM_TIME {
                if !matches!(v, RosValue::Boolean(_)) {
                    return Err(format!("'{name}' is a bool, not {}", type_name(v)));
                }
                continue;
            }
            let declared = self.declared.get(name).ok_or_else(|| format!("'{name}' is not a parameter of this node"))?;
            if std::mem::discriminant(declared) != std::mem::discriminant(v) {
                return Err(format!("'{name}' is {}, not {} (a ROS 2 parameter keeps its type)", type_name(declared), type_name(v)));
            }
            if !applies_while_running(name) {
                if declared == v {
                    continue;
                }
                return Err(format!("'{name}' is read at start; restart ff3d with the new value (launch file or --ros-args -p)"));
            }
            let value = from_ros_value(v).ok_or_else(|| format!("'{name}': {} is not a value ff3d takes", type_name(v)))?;
            next.set(name, &value).map_err(|e| e.to_string())?;
        }
        next.validate().map_err(|e| e.to_string())?;
        Ok(next)
    }

    /// ros2-client's validator: one value, checked with all the others.
    pub fn check(&self, name: &str, v: &RosValue) -> Result<(), String> {
        let state = self.state.lock().expect("parameter lock");
        self.changed(&state.params, &[(name, v)]).map(|_| ())
    }

    /// Makes the `changes`, if [`SettableParams::changed`] allows them, and records for the
    /// worker the names whose value changed.
    fn set_all(&self, changes: &[(&str, &RosValue)]) -> Result<(), String> {
        let mut state = self.state.lock().expect("parameter lock");
        let next = self.changed(&state.params, changes)?;
        let (before, after) = (state.params.entries(), next.entries());
        for (old, new) in before.iter().zip(&after) {
            // The store runs the set action for every declared value at start: no change then.
            if old.value != new.value && !state.changed.contains(&new.name) {
                state.changed.push(new.name.clone());
            }
        }
        state.params = next;
        Ok(())
    }

    /// ros2-client's set action, after the validator passed.
    pub fn set(&self, name: &str, v: &RosValue) -> Result<(), String> {
        self.set_all(&[(name, v)])
    }

    /// The parameters and the names set since the last call (each once), if any were.
    pub fn take_changes(&self) -> Option<(Params, Vec<String>)> {
        let mut state = self.state.lock().expect("parameter lock");
        (!state.changed.is_empty()).then(|| (state.params.clone(), std::mem::take(&mut state.changed)))
    }

    fn snapshot(&self) -> SetState {
        self.state.lock().expect("parameter lock").clone()
    }

    fn restore(&self, snapshot: SetState) {
        *self.state.lock().expect("parameter lock") = snapshot;
    }
}

/// Node options declaring every parameter with its value, the start-only ones refusing a
/// change, the others checked with the rest and handed to `settable`. ros2-client's parameter
/// services are off: [`ParameterServices`] serves them; so is its `/rosout` writer, which keeps
/// one line for a late console (the node writes rcl's, see `ros::rosout_qos`).
pub fn node_options(params: &Params, settable: &Arc<SettableParams>) -> NodeOptions {
    let mut options = NodeOptions::new().enable_rosout(false).start_parameter_services(false);
    for e in params.entries() {
        options = options.declare_parameter(&e.name, to_ros_value(&e.value));
    }
    let check = settable.clone();
    options = options.parameter_validator(Box::new(move |name: &str, v: &RosValue| check.check(name, v)));
    let apply = settable.clone();
    options.parameter_set_action(Box::new(move |name: &str, v: &RosValue| apply.set(name, v)))
}

/// The request/reply mapping of services for the ROS 2 middleware `RMW_IMPLEMENTATION` names,
/// so that `ros2 param` works from that middleware: rmw_cyclonedds_cpp puts its own header in
/// the payload; rmw_fastrtps_cpp (Jazzy's and Humble's default, and what an unset variable
/// means) uses RPC over DDS's enhanced mapping, as rmw_connextdds does by default. Topics do
/// not depend on it.
pub fn service_mapping(rmw_implementation: Option<&str>) -> ServiceMapping {
    match rmw_implementation.map(str::trim) {
        Some("rmw_cyclonedds_cpp") => ServiceMapping::Cyclone,
        _ => ServiceMapping::Enhanced,
    }
}

/// Requests a service answers in one call of [`ParameterServices::serve`]: the reader loop
/// goes back to the input topics in between.
pub const REQUESTS_PER_SERVE: usize = 16;

/// `ros2 param describe`'s text for ROS 2's own parameter (ff3d's come from `Params::entries`).
const USE_SIM_TIME_DESCRIPTION: &str = "ROS 2's: the node's clock follows /clock (the diagnostics' stamps); ff3d stamps its other outputs with their input's stamp either way";

/// The six services of `ros2 param` (list, get, set, describe, dump and load use them) and
/// rqt's parameter editor.
pub struct ParameterServices {
    get: Server<GetParametersRequest, GetParametersResponse>,
    get_types: Server<GetParameterTypesRequest, GetParameterTypesResponse>,
    set: Server<SetParametersRequest, SetParametersResponse>,
    set_atomically: Server<SetParametersRequest, SetParametersAtomicallyResponse>,
    list: Server<ListParametersRequest, ListParametersResponse>,
    describe: Server<DescribeParametersRequest, DescribeParametersResponse>,
    /// Each parameter's description, by name.
    descriptions: HashMap<String, &'static str>,
    settable: Arc<SettableParams>,
}

impl ParameterServices {
    pub fn new(node: &mut Node, params: &Params, settable: Arc<SettableParams>, mapping: ServiceMapping) -> Result<Self> {
        // rclcpp's service QoS: reliable, volatile, keep last 10.
        let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 10 });
        let fqn = node.fully_qualified_name();
        macro_rules! server {
            ($service:literal, $type:literal) => {{
                let name = Name::new(&fqn, $service).map_err(|e| anyhow::anyhow!("service name {fqn}/{}: {e:?}", $service))?;
                node.create_server(mapping, &name, &ServiceTypeName::new("rcl_interfaces", $type), qos.clone(), qos.clone()).map_err(|e| anyhow::anyhow!("{fqn}/{}: {e:?}", $service))?
            }};
        }
        let mut descriptions: HashMap<String, &'static str> = params.entries().into_iter().map(|e| (e.name, e.description)).collect();
        descriptions.insert(USE_SIM_TIME.into(), USE_SIM_TIME_DESCRIPTION);
        Ok(ParameterServices {
            get: server!("get_parameters", "GetParameters"),
            get_types: server!("get_parameter_types", "GetParameterTypes"),
            set: server!("set_parameters", "SetParameters"),
            set_atomically: server!("set_parameters_atomically", "SetParametersAtomically"),
            list: server!("list_parameters", "ListParameters"),
            describe: server!("describe_parameters", "DescribeParameters"),
            descriptions,
            settable,
        })
    }

    /// Answers the requests waiting (at most [`REQUESTS_PER_SERVE`] a service), without
    /// blocking. Returns how many were answered and the errors met (a request that could not be
    /// read, which is consumed, or answered), for the caller to log and count.
    pub fn serve(&self, node: &Node) -> (usize, Vec<String>) {
        let mut answered = 0;
        let mut errors = Vec::new();
        macro_rules! each_request {
            ($server:expr, $service:literal, |$req:ident| $answer:expr) => {
                for _ in 0..REQUESTS_PER_SERVE {
                    match $server.receive_request() {
                        Ok(Some((id, $req))) => {
                            answered += 1;
                            if let Err(e) = $server.send_response(id, $answer) {
                                errors.push(format!("{}: answering: {e:?}", $service));
                            }
                        }
                        Ok(None) => break,
                        Err(e) => errors.push(format!("{}: unreadable request: {e:?}", $service)),
                    }
                }
            };
        }
        each_request!(self.get, "get_parameters", |req| GetParametersResponse { values: declared_values(node, &req.names).iter().map(|v| raw::ParameterValue::from(v.clone())).collect() });
        each_request!(self.get_types, "get_parameter_types", |req| GetParameterTypesResponse { values: declared_values(node, &req.names).iter().map(RosValue::to_parameter_type_raw).collect() });
        each_request!(self.list, "list_parameters", |req| ListParametersResponse { result: list_parameters(&node.list_parameters(), &req.prefixes, req.depth) });
        each_request!(self.describe, "describe_parameters", |req| DescribeParametersResponse { values: self.descriptors(node, &req.names) });
        // Each value alone, in order, as rclcpp does.
        each_request!(self.set, "set_parameters", |req| SetParametersResponse {
            results: req.parameter.into_iter().map(Parameter::from).map(|p| raw::SetParametersResult::from(self.set_one(node, &p.name, p.value))).collect()
        });
        each_request!(self.set_atomically, "set_parameters_atomically", |req| SetParametersAtomicallyResponse {
            result: self.set_together(node, req.parameter.into_iter().map(Parameter::from).collect()).into()
        });
        (answered, errors)
    }

    fn set_one(&self, node: &Node, name: &str, value: RosValue) -> Result<(), String> {
        if !node.has_parameter(name) {
            return Err(format!("'{name}' is not a parameter of this node"));
        }
        // ros2-client's store runs the validator and the set action, and publishes the event.
        node.set_parameter(name, value)
    }

    /// All of `parameters` or none: checked as a whole, so the order within the request does
    /// not matter (`nbv.reach_min_m` and `nbv.reach_max_m` raised together). Unlike rclcpp,
    /// `/parameter_events` gets one event per value (ros2-client has no atomic set to call).
    fn set_together(&self, node: &Node, parameters: Vec<Parameter>) -> Result<(), String> {
        for (i, p) in parameters.iter().enumerate() {
            if parameters[..i].iter().any(|q| q.name == p.name) {
                return Err(format!("'{}' is given twice; nothing set", p.name));
            }
        }
        let before = self.settable.snapshot();
        let changes: Vec<(&str, &RosValue)> = parameters.iter().map(|p| (p.name.as_str(), &p.value)).collect();
        self.settable.set_all(&changes).map_err(|e| format!("{e}; nothing set"))?;
        // Each value into the store (and /parameter_events): names unique, types checked and
        // the whole already made, the validator refuses none. Were one refused, the values
        // before it are put back.
        let mut written: Vec<(String, RosValue)> = Vec::new();
        for p in parameters {
            let old = node.get_parameter(&p.name).unwrap_or(RosValue::NotSet);
            if let Err(e) = node.set_parameter(&p.name, p.value) {
                self.settable.restore(before);
                for (name, old) in written.into_iter().rev() {
                    let _ = node.set_parameter(&name, old);
                }
                return Err(format!("'{}': {e}; nothing set", p.name));
            }
            written.push((p.name, old));
        }
        Ok(())
    }

    /// rclcpp answers nothing when a name is not declared; so does this.
    fn descriptors(&self, node: &Node, names: &[String]) -> Vec<raw::ParameterDescriptor> {
        let described: Option<Vec<raw::ParameterDescriptor>> = names
            .iter()
            .map(|name| {
                let value = node.get_parameter(name)?;
                let ff3d_own = name != USE_SIM_TIME;
                let running = applies_while_running(name);
                let constraints = match (ff3d_own, running) {
                    (false, _) => "",
                    (true, true) => "applies from the next scan; checked with the other parameters when set",
                    (true, false) => "read at start: set it in the params file or with --ros-args -p",
                };
                Some(raw::ParameterDescriptor {
                    name: name.clone(),
                    r#type: RosValue::to_parameter_type_raw(&value),
                    description: self.descriptions.get(name).copied().unwrap_or_default().to_string(),
                    additional_constraints: constraints.to_string(),
                    read_only: ff3d_own && !running,
                    dynamic_typing: false,
                    floating_point_range: match (closed_range(name), &value) {
                        (Some((from_value, to_value)), RosValue::Double(_)) => vec![raw::FloatingPointRange { from_value, to_value, step: 0.0 }],
                        _ => Vec::new(),
                    },
                    integer_range: match (closed_range(name), &value) {
                        (Some((from, to)), RosValue::Integer(_)) => vec![raw::IntegerRange { from_value: from as i64, to_value: to as i64, step: 1 }],
                        _ => Vec::new(),
                    },
                })
            })
            .collect();
        described.unwrap_or_default()
    }
}

/// The values of `names`, or none when one is not declared: rclcpp's get and get-types
/// services answer an empty list then (ros2-client's answered "not set" for that name).
fn declared_values(node: &Node, names: &[String]) -> Vec<RosValue> {
    names.iter().map(|name| node.get_parameter(name)).collect::<Option<Vec<_>>>().unwrap_or_default()
}

/// `ListParameters` as rclcpp answers it: with no prefix, the names with fewer than `depth`
/// dots (`depth` 0: all); with prefixes, the names equal to one, or under `prefix.` with fewer
/// than `depth` dots after the prefix (so 2 lists its direct children); and the namespaces (up
/// to the last dot) of the names listed.
pub fn list_parameters(names: &[String], prefixes: &[String], depth: u64) -> ListParametersResult {
    let within_depth = |s: &str| depth == 0 || (s.matches('.').count() as u64) < depth;
    let mut result = ListParametersResult { names: Vec::new(), prefixes: Vec::new() };
    let mut sorted = names.to_vec();
    sorted.sort();
    for name in sorted {
        let listed = if prefixes.is_empty() {
            within_depth(&name)
        } else {
            prefixes.iter().any(|p| name == *p || name.strip_prefix(p.as_str()).is_some_and(|rest| rest.starts_with('.') && within_depth(rest)))
        };
        if listed {
            if let Some((namespace, _)) = name.rsplit_once('.') {
                if !result.prefixes.iter().any(|p| p == namespace) {
                    result.prefixes.push(namespace.to_string());
                }
            }
            result.names.push(name);
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn list_follows_rclcpp() {
        let all = names(&["use_sim_time", "detect.score_threshold", "detect.weights", "nbv.reach_min_m", "a.b.c"]);
        let r = list_parameters(&all, &[], 0);
        assert_eq!(r.names.len(), 5);
        assert_eq!(r.prefixes, names(&["a.b", "detect", "nbv"]));
        // Depth 1: no dot at all.
        assert_eq!(list_parameters(&all, &[], 1).names, names(&["use_sim_time"]));
        assert_eq!(list_parameters(&all, &[], 2).names, names(&["detect.score_threshold", "detect.weights", "nbv.reach_min_m", "use_sim_time"]));
        // Under a prefix the depth counts the dot after it too: 2 lists its direct children.
        assert!(list_parameters(&all, &names(&["detect"]), 1).names.is_empty());
        let r = list_parameters(&all, &names(&["detect"]), 2);
        assert_eq!(r.names, names(&["detect.score_threshold", "detect.weights"]));
        assert_eq!(r.prefixes, names(&["detect"]));
        // "a" at depth 2 reaches a.b but not a.b.c; a prefix matches whole segments only.
        assert!(list_parameters(&all, &names(&["a"]), 2).names.is_empty());
        assert_eq!(list_parameters(&all, &names(&["a"]), 3).names, names(&["a.b.c"]));
        assert!(list_parameters(&all, &names(&["det"]), 0).names.is_empty());
        assert_eq!(list_parameters(&all, &names(&["nbv.reach_min_m"]), 1).names, names(&["nbv.reach_min_m"]));
    }

    #[test]
    fn the_service_mapping_follows_rmw_implementation() {
        assert_eq!(service_mapping(Some("rmw_cyclonedds_cpp")), ServiceMapping::Cyclone);
        for rmw in [None, Some("rmw_fastrtps_cpp"), Some("rmw_fastrtps_dynamic_cpp"), Some("rmw_connextdds"), Some("")] {
            assert_eq!(service_mapping(rmw), ServiceMapping::Enhanced, "{rmw:?}");
        }
    }

    #[test]
    fn changes_are_checked_as_a_whole() {
        let settable = SettableParams::new(Params::default());
        let (min, max) = (RosValue::Double(0.85), RosValue::Double(0.9));
        // Alone, a minimum above today's maximum is refused; with the maximum, both are made.
        assert!(settable.check("nbv.reach_min_m", &min).unwrap_err().contains("nbv.reach"));
        settable.set_all(&[("nbv.reach_min_m", &min), ("nbv.reach_max_m", &max)]).unwrap();
        let (params, set) = settable.take_changes().unwrap();
        assert_eq!((params.nbv.reach_min_m, params.nbv.reach_max_m), (0.85, 0.9));
        assert_eq!(set, names(&["nbv.reach_min_m", "nbv.reach_max_m"]));
        // A start-only change refuses the whole; its start value passes.
        let lidar = RosValue::String("/other".into());
        let err = settable.set_all(&[("detect.score_threshold", &RosValue::Double(0.5)), ("topics.lidar", &lidar)]).unwrap_err();
        assert!(err.contains("read at start"), "{err}");
        assert!(settable.take_changes().is_none());
        let start = to_ros_value(&ParamValue::String(Params::default().topics.lidar));
        settable.set_all(&[("topics.lidar", &start), (USE_SIM_TIME, &RosValue::Boolean(true))]).unwrap();
        assert!(settable.take_changes().is_none(), "an unchanged value is no change");
        // Only the values that changed are recorded.
        settable.set_all(&[("nbv.reach_min_m", &min), ("detect.score_threshold", &RosValue::Double(0.3))]).unwrap();
        assert_eq!(settable.take_changes().unwrap().1, names(&["detect.score_threshold"]));
        // ros2-client's store keeps a parameter's type; so does the check, so that the two agree.
        for (name, v) in [("nbv.reach_max_m", RosValue::Integer(1)), ("map.crop_box_m", RosValue::IntegerArray(vec![0; 6])), (USE_SIM_TIME, RosValue::Integer(1)), ("topics.lidar", RosValue::StringArray(vec![]))] {
            let err = settable.check(name, &v).unwrap_err();
            assert!(err.contains("is a") || err.contains("is an"), "{name}: {err}");
        }
        assert!(settable.check("no.such_parameter", &RosValue::Double(1.0)).unwrap_err().contains("not a parameter"));
        for name in ["detect.score_threshold", "topics.lidar", USE_SIM_TIME] {
            assert!(settable.check(name, &RosValue::NotSet).unwrap_err().contains("cannot be deleted"), "{name}");
        }
    }
}
