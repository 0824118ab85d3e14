//! A stand-in for `vibroplant serve`: the server's services on a prefix,
//! created from the server's own [`PlantServices`] definitions and driven by
//! the test, so the client can be tested without the server binary. `fake_server_child` runs one in a child process (the test
//! executable re-run in a child mode) for crash tests.

#![allow(dead_code)]

use std::time::Duration;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use vibroplant_client::PlantServices;
use vibroplant_schemas::{ForceCommand, PlantState, ServerStatus, ServiceNames};
pub use vibroplant_testkit::ChildGuard;

pub type TestResult = Result<(), Box<dyn core::error::Error>>;

/// The services a vibroplant server creates, with a publisher on `state`
/// and `status` and a subscriber on `force`.
#[derive(Debug)]
pub struct FakeServer {
    pub state: Publisher<ipc::Service, PlantState, ()>,
    pub status: Publisher<ipc::Service, ServerStatus, ()>,
    pub force: Subscriber<ipc::Service, ForceCommand, ()>,
    pub state_event: Notifier<ipc::Service>,
    pub state_service: publish_subscribe::PortFactory<ipc::Service, PlantState, ()>,
    pub force_service: publish_subscribe::PortFactory<ipc::Service, ForceCommand, ()>,
    pub status_service: publish_subscribe::PortFactory<ipc::Service, ServerStatus, ()>,
    pub event_services: Vec<event::PortFactory<ipc::Service>>,
    pub node: Node<ipc::Service>,
    pub tick: u64,
}

impl FakeServer {
    pub fn new(prefix: &str) -> Result<Self, Box<dyn core::error::Error>> {
        let services = PlantServices::new(prefix)?;
        let node = vibroplant_client::testing::peer_node("vibroplant-fake-server")?;
        // The server's own definitions: clients open exactly these.
        let state_service = services.state(&node).create()?;
        let force_service = services.force(&node).create()?;
        let status_service = services.status(&node).create()?;
        let state_event_service = services.state_event(&node).create()?;
        let force_event_service = services.force_event(&node).create()?;
        let state = state_service.publisher_builder().create()?;
        let status = status_service.publisher_builder().create()?;
        let force = force_service.subscriber_builder().create()?;
        let state_event = state_event_service.notifier_builder().create()?;
        Ok(Self {
            state,
            status,
            force,
            state_event,
            state_service,
            force_service,
            status_service,
            event_services: vec![state_event_service, force_event_service],
            node,
            tick: 0,
        })
    }

    /// Publishes the next tick, echoing `applied` (seq, sent_at_ns, force).
    pub fn publish(
        &mut self,
        applied: Option<ForceCommand>,
    ) -> Result<PlantState, Box<dyn core::error::Error>> {
        self.tick += 1;
        let mut state = PlantState {
            tick: self.tick,
            sim_time_s: self.tick as f64 * 1e-4,
            published_at_ns: vibroplant_client::monotonic_ns(),
            ..PlantState::default()
        };
        if let Some(cmd) = applied {
            state.force_applied_n = cmd.force_n;
            state.applied_seq = cmd.seq;
            state.applied_sent_at_ns = cmd.sent_at_ns;
        }
        self.publish_raw(state)?;
        Ok(state)
    }

    /// Publishes `state` as is (e.g. with a wrong schema version).
    pub fn publish_raw(&mut self, state: PlantState) -> Result<(), Box<dyn core::error::Error>> {
        self.state.loan_uninit()?.write_payload(state).send()?;
        self.state_event.notify()?;
        Ok(())
    }

    /// The newest force command received, if any.
    pub fn latest_force(&self) -> Result<Option<ForceCommand>, Box<dyn core::error::Error>> {
        let mut newest = None;
        while let Some(sample) = self.force.receive()? {
            newest = Some(*sample);
        }
        Ok(newest)
    }
}

/// Env variable that turns the test executable into a fake server child.
pub const CHILD_ENV: &str = "VIBROPLANT_FAKE_SERVER_PREFIX";

/// Runs the fake server loop (1 kHz, echoing forces) if this process was
/// started by [`spawn_fake_server_child`]; returns at once otherwise.
pub fn fake_server_child_entry() {
    let Ok(prefix) = std::env::var(CHILD_ENV) else {
        return;
    };
    let mut server = FakeServer::new(&prefix).expect("fake server child: create services");
    let mut applied = None;
    loop {
        if let Some(cmd) = server.latest_force().expect("receive force") {
            applied = Some(cmd);
        }
        server.publish(applied).expect("publish state");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Starts this test executable as a fake server child on `prefix`, running
/// `entry_test` (a test that calls [`fake_server_child_entry`]); returns
/// once its state service exists.
pub fn spawn_fake_server_child(prefix: &str, entry_test: &str) -> ChildGuard {
    let child = vibroplant_testkit::spawn_self(entry_test, CHILD_ENV, prefix);
    let name = ServiceName::new(&ServiceNames::new(prefix).status).expect("service name");
    for _ in 0..2000 {
        if ipc::Service::does_exist(
            &name,
            vibroplant_client::Domain::from_env().unwrap().config(),
            MessagingPattern::PublishSubscribe,
        )
        .unwrap_or(false)
        {
            return child;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("fake server child on {prefix} did not start");
}
