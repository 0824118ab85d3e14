//! Every wire type is a valid iceoryx2 payload: samples survive a round trip
//! through real publish–subscribe and request–response services, registered
//! under their explicit type names.
//!
//! The services are `local` (process-local, nothing left on disk) and every
//! name carries the process id, so parallel test runs never meet.

use iceoryx2::prelude::*;
use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, ServerStatus, ServiceNames, flags,
    mass, op,
};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// A node and service names no other test or process uses.
fn unique(test: &str) -> Result<(Node<local::Service>, ServiceNames), Box<dyn core::error::Error>> {
    let pid = std::process::id();
    let node = NodeBuilder::new()
        .name(&NodeName::new(&format!("vibroplant-schemas-{test}-{pid}"))?)
        .create::<local::Service>()?;
    let names = ServiceNames::new(&format!("vibroplant-schemas-test/{pid}/{test}"));
    Ok((node, names))
}

#[test]
fn plant_state_round_trips_through_publish_subscribe() -> TestResult {
    let (node, names) = unique("pubsub")?;
    let service = node
        .service_builder(&names.state.as_str().try_into()?)
        .publish_subscribe::<PlantState>()
        .create()?;
    let payload = &service.static_config().message_type_details().payload;
    assert_eq!(*payload.type_name(), "vibroplant::PlantState");
    let publisher = service.publisher_builder().create()?;
    let subscriber = service.subscriber_builder().create()?;

    let mut sent = PlantState {
        flags: flags::INPUT_STALE | flags::OVERRUN,
        tick: 42,
        sim_time_s: 0.0042,
        force_applied_n: -3.25,
        applied_seq: 41,
        applied_sent_at_ns: 1_000,
        published_at_ns: 2_000,
        ..PlantState::default()
    };
    sent.x_m[mass::TRAY] = 1e-3;
    sent.v_m_s[mass::FRAME] = -2e-2;
    sent.a_m_s2[mass::ARMATURE] = 9.81;
    publisher.loan_uninit()?.write_payload(sent).send()?;

    let sample = subscriber.receive()?.ok_or("no sample received")?;
    assert_eq!(*sample, sent);
    assert!(subscriber.receive()?.is_none());
    Ok(())
    // Ports, service and node drop here; local services leave nothing behind.
}

#[test]
fn control_round_trips_through_request_response() -> TestResult {
    let (node, names) = unique("control")?;
    let service = node
        .service_builder(&names.control.as_str().try_into()?)
        .request_response::<ControlRequest, ControlResponse>()
        .create()?;
    let server = service.server_builder().create()?;
    let client = service.client_builder().create()?;

    let request = ControlRequest::set_config("plant.m_a", "12.5")?;
    let pending = client.send_copy(request)?;
    let active = server.receive()?.ok_or("no request received")?;
    assert_eq!(*active, request);
    assert_eq!(active.key(), Ok("plant.m_a"));
    active.send_copy(ControlResponse::success("plant.m_a = 12.5 kg"))?;

    let response = pending.receive()?.ok_or("no response received")?;
    assert!(response.is_ok());
    assert_eq!(response.message(), Ok("plant.m_a = 12.5 kg"));
    assert_eq!(ControlRequest::new(op::PAUSE).op, op::PAUSE);
    Ok(())
}

#[test]
fn every_type_opens_a_service_under_its_explicit_type_name() -> TestResult {
    fn check<T: core::fmt::Debug + ZeroCopySend + 'static>(
        node: &Node<local::Service>,
        service_name: &str,
        type_name: &str,
    ) -> TestResult {
        let service = node
            .service_builder(&service_name.try_into()?)
            .publish_subscribe::<T>()
            .create()?;
        let payload = &service.static_config().message_type_details().payload;
        assert_eq!(*payload.type_name(), type_name);
        assert_eq!(payload.size(), size_of::<T>());
        assert_eq!(payload.alignment(), align_of::<T>());
        Ok(())
    }
    let (node, names) = unique("types")?;
    check::<ForceCommand>(&node, &names.force, "vibroplant::ForceCommand")?;
    check::<PlantState>(&node, &names.state, "vibroplant::PlantState")?;
    check::<ServerStatus>(&node, &names.status, "vibroplant::ServerStatus")?;
    let control = format!("{}/request", names.control);
    check::<ControlRequest>(&node, &control, "vibroplant::ControlRequest")?;
    let control = format!("{}/response", names.control);
    check::<ControlResponse>(&node, &control, "vibroplant::ControlResponse")?;
    Ok(())
}
