//! The iceoryx2 service type of the lockstep: iceoryx2's inter-process
//! service with one part changed, its events.
//!
//! iceoryx2's `ipc::Service` wakes a listener through a Unix datagram
//! socket. Each notification is a `sendto`, and each timed wait sets the
//! socket's timeout and blocking mode (`setsockopt`, `fcntl`) around its
//! `recvfrom`s: about eight system calls per node and step, as `perf trace`
//! counts them. Here the wake-up is a process-shared semaphore in the
//! event's shared memory (iceoryx2's own `SemaphoreShmCountingBitSet`): a
//! notification posts it, a futex wake only when the listener sleeps, and a
//! wait is one futex wait. Everything else is `ipc::Service`'s, so the
//! publish-subscribe services, names and files are the same.
//!
//! One thing a socket gave that a semaphore does not: notifying a listener
//! whose process is gone fails at once with a socket, and succeeds with a
//! semaphore. The host finds such a node by its exit status instead, looked
//! up after each quiet 20 ms of a step ([`crate::ipc::IpcLink`]).

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::internal::ServiceInternal;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

/// `ipc::Service` with semaphore events (see the module's documentation).
#[derive(Debug, Clone)]
pub struct Lockstep {}

impl iceoryx2::service::Service for Lockstep {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> = dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> = dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> = dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl ServiceInternal<Lockstep> for Lockstep {}
